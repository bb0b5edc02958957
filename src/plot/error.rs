//! Why a plot or a benchmark's output file cannot be made: [`PlotError`].

use std::path::PathBuf;

/// What plotters reports when drawing on an SVG document fails (its backend's errors are I/O errors).
pub type SvgDrawError = plotters::drawing::DrawingAreaErrorKind<std::io::Error>;

/// Why a plot (or a benchmark's CSV) cannot be made. Drawing into a string fails only on a layout
/// plotters refuses; the rest is the data (nothing to plot) or the files.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Plotters failed while drawing.
    #[error(transparent)]
    Draw(#[from] SvgDrawError),
    /// A Fig. 5 panel or a benchmark's SVG failed (what failed shown in the message, not given as the
    /// source).
    #[error("drawing the SVG: {0}")]
    Svg(Box<PlotError>),
    /// A Fig. 6 panel failed (shown in the message, not given as the source).
    #[error("plot: {0}")]
    Panel(SvgDrawError),
    /// A Fig. 6 file `path` could not be rendered; the source says why.
    #[error("rendering {}", path.display())]
    Rendering {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<PlotError>,
    },
    /// The single-joint study has no run of this disturbance (its key) to plot.
    #[error("no {0} run to plot")]
    NoRun(&'static str),
    /// No curve or no run to plot.
    #[error("nothing to plot")]
    Nothing,
    /// A run to plot has no samples.
    #[error("a run is empty")]
    EmptyRun,
    /// A value at or below 0 on a log axis.
    #[error("log axis: x must be > 0")]
    LogAxis,
    /// A benchmark's CSV cannot be formatted.
    #[error(transparent)]
    Csv(#[from] csv::Error),
    /// A CSV writer could not hand back its text.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A CSV text is not UTF-8 (never: every field is).
    #[error(transparent)]
    Utf8(#[from] std::string::FromUtf8Error),
    /// An output file or its folder cannot be written.
    #[error(transparent)]
    Output(#[from] crate::files::OutputError),
}

/// The text of a CSV writer's buffer.
///
/// # Errors
/// The writer's last flush, or text that is not UTF-8.
pub(crate) fn csv_text(w: csv::Writer<Vec<u8>>) -> Result<String, PlotError> {
    let bytes = w.into_inner().map_err(|e| e.into_error())?;
    Ok(String::from_utf8(bytes)?)
}
