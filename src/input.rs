//! Reading the files a user names on the command line (`--scenario`, `--config` and `robot.params_file`,
//! `--replay`, `--plant replay:FILE`, `study ts-curve --from-run/--from-bench`, `study merge`).
//!
//! Every such file goes through [`open_regular`]: its metadata is read *before* it is opened, so a FIFO
//! (which blocks `open` until a writer comes), a directory, a character device such as `/dev/zero` or a
//! socket is refused at once, by path and by what it is. The file is then opened (non-blocking, in case
//! it was swapped for a FIFO between the two looks) and its metadata checked again on the open file.
//!
//! A size bound is kept twice: the metadata length is checked first (a regular file saying it is too long
//! is refused without a read), and no more than `max + 1` bytes are ever read ([`Read::take`] in
//! [`read_bounded`], [`Bounded`] for the readers that stream), so that the bound holds where the
//! metadata length lies (`/proc`-like files report 0). Each caller keeps its own bound:
//!
//! | input | bound |
//! |---|---|
//! | `--scenario` | [`crate::scenario::MAX_SCENARIO_BYTES`] (1 MiB) |
//! | `--config`, `robot.params_file` | `deltaloop_sim::delta::params::MAX_FILE_BYTES` (1 MiB) |
//! | `--replay` | streamed; the record's header and block bounds ([`crate::runtime::capture::record`]) |
//! | `--plant replay:FILE` | [`crate::runtime::capture::counts_replay::MAX_REPLAY_BYTES`] (4 GiB), streamed, lines of at most [`crate::runtime::capture::counts_replay::MAX_REPLAY_LINE_BYTES`] |
//! | `study ts-curve --from-run/--from-bench`, `study merge` | [`crate::cli::study::MAX_STUDY_JSON_BYTES`] (256 MiB) |

use std::io::Read;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::{Path, PathBuf};

use deltaloop_number::cut;

/// A user-named input file that was refused.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Its metadata cannot be read, or it cannot be opened or read.
    #[error("{}: {error}", label(flag, path))]
    Io {
        /// The flag (or subcommand) that named it.
        flag: String,
        /// The file.
        path: PathBuf,
        /// Why (shown in the message, so not given as the source: a chain would print it twice).
        error: std::io::Error,
    },
    /// Not a regular file (a FIFO would block the open, a device or a directory has no end or no text).
    #[error(
        "{}: {kind}, not a regular file (it is read from a regular file)",
        label(flag, path)
    )]
    NotRegular {
        /// The flag (or subcommand) that named it.
        flag: String,
        /// The file.
        path: PathBuf,
        /// What it is: "a FIFO", "a folder", "a character device"...
        kind: &'static str,
    },
    /// Longer than the bound.
    #[error(
        "{}: longer than {max} bytes, the most {flag} reads",
        label(flag, path)
    )]
    TooLarge {
        /// The flag (or subcommand) that named it.
        flag: String,
        /// The file.
        path: PathBuf,
        /// The bound, bytes.
        max: u64,
    },
    /// Not UTF-8 text.
    #[error("{}: not UTF-8 text ({error})", label(flag, path))]
    NotText {
        /// The flag (or subcommand) that named it.
        flag: String,
        /// The file.
        path: PathBuf,
        /// Where the bytes stop being UTF-8 (shown in the message, not given as the source).
        error: std::string::FromUtf8Error,
    },
}

/// `flag` and `path` as the command line spells them (`--scenario s.toml`, `--plant replay:t.csv`).
/// A path longer than [`MAX_ECHO_BYTES`](deltaloop_number::MAX_ECHO_BYTES) is cut ([`cut`]).
fn label(flag: &str, path: &Path) -> String {
    let shown = cut(&path.display().to_string());
    if flag.ends_with(':') {
        format!("{flag}{shown}")
    } else {
        format!("{flag} {shown}")
    }
}

/// Opens `path` (named by `flag`) for reading, after checking that it is a regular file no longer than
/// `max` bytes by its metadata (`None`: no bound by length). The check comes before the open, so a FIFO
/// is refused without blocking; the open file's metadata is checked again.
///
/// # Errors
/// [`InputError::Io`], [`InputError::NotRegular`] or [`InputError::TooLarge`], naming `flag` and `path`.
pub fn open_regular(
    path: &Path,
    flag: &str,
    max: Option<u64>,
) -> Result<std::fs::File, InputError> {
    let io = |error| InputError::Io {
        flag: flag.to_string(),
        path: path.to_path_buf(),
        error,
    };
    let check = |meta: std::fs::Metadata| -> Result<(), InputError> {
        if !meta.is_file() {
            return Err(InputError::NotRegular {
                flag: flag.to_string(),
                path: path.to_path_buf(),
                kind: crate::files::file_kind(meta.file_type()),
            });
        }
        match max {
            Some(max) if meta.len() > max => Err(InputError::TooLarge {
                flag: flag.to_string(),
                path: path.to_path_buf(),
                max,
            }),
            _ => Ok(()),
        }
    };
    check(std::fs::metadata(path).map_err(io)?)?;
    // O_NONBLOCK: should the path have become a FIFO since the look above, the open still returns (and
    // the check below refuses it); on a regular file it changes nothing.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io)?;
    check(file.metadata().map_err(io)?)?;
    Ok(file)
}

/// Reads all of `path` (named by `flag`), a regular file of at most `max` bytes: at most `max + 1`
/// bytes are read whatever its metadata says.
///
/// # Errors
/// As [`open_regular`], and [`InputError::TooLarge`] when more than `max` bytes are there to read.
pub fn read_bounded(path: &Path, flag: &str, max: u64) -> Result<Vec<u8>, InputError> {
    let file = open_regular(path, flag, Some(max))?;
    let mut bytes = Vec::new();
    file.take(max.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|error| InputError::Io {
            flag: flag.to_string(),
            path: path.to_path_buf(),
            error,
        })?;
    if bytes.len() as u64 > max {
        return Err(InputError::TooLarge {
            flag: flag.to_string(),
            path: path.to_path_buf(),
            max,
        });
    }
    Ok(bytes)
}

/// [`read_bounded`], as UTF-8 text.
///
/// # Errors
/// As [`read_bounded`], and [`InputError::NotText`].
pub fn read_text(path: &Path, flag: &str, max: u64) -> Result<String, InputError> {
    String::from_utf8(read_bounded(path, flag, max)?).map_err(|error| InputError::NotText {
        flag: flag.to_string(),
        path: path.to_path_buf(),
        error,
    })
}

/// A reader for the inputs that stream: it fails (`InvalidData`, the message naming the flag, the path
/// and the bound) once more than `max_bytes` bytes have been read, or a line (text up to a `\n`) is longer
/// than `max_line_bytes` (`None`: a binary file, no line bound).
pub struct Bounded<R> {
    inner: R,
    label: String,
    max_bytes: u64,
    max_line_bytes: Option<u64>,
    read: u64,
    since_newline: u64,
}

impl<R: Read> Bounded<R> {
    /// Bounds `inner`, the file `path` named by `flag`.
    pub fn new(
        inner: R,
        path: &Path,
        flag: &str,
        max_bytes: u64,
        max_line_bytes: Option<u64>,
    ) -> Bounded<R> {
        Bounded {
            inner,
            label: label(flag, path),
            max_bytes,
            max_line_bytes,
            read: 0,
            since_newline: 0,
        }
    }
}

impl<R: Read> Read for Bounded<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        // never ask for more than one byte past the bound
        let room = (self.max_bytes - self.read.min(self.max_bytes)).saturating_add(1);
        let want = buf.len().min(usize::try_from(room).unwrap_or(usize::MAX));
        let n = self.inner.read(&mut buf[..want])?;
        self.read += n as u64;
        if self.read > self.max_bytes {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: longer than {} bytes", self.label, self.max_bytes),
            ));
        }
        if let Some(max_line) = self.max_line_bytes {
            for &b in &buf[..n] {
                if b == b'\n' {
                    self.since_newline = 0;
                } else {
                    self.since_newline += 1;
                    if self.since_newline > max_line {
                        return Err(std::io::Error::new(
                            std::io::ErrorKind::InvalidData,
                            format!("{}: a line longer than {max_line} bytes", self.label),
                        ));
                    }
                }
            }
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::files::tests::scratch;

    #[test]
    fn a_regular_file_within_the_bound_is_read() {
        let p = scratch("input-ok").join("f.txt");
        std::fs::write(&p, "abc").unwrap();
        assert_eq!(read_text(&p, "--x", 3).unwrap(), "abc");
        let e = read_text(&p, "--x", 2).unwrap_err().to_string();
        assert!(
            e.contains("--x") && e.contains("f.txt") && e.contains("2 bytes"),
            "{e}"
        );
        std::fs::remove_dir_all(p.parent().unwrap()).unwrap();
    }

    #[test]
    fn devices_and_directories_are_refused_by_what_they_are() {
        let e = read_text(Path::new("/dev/zero"), "--x", 10)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/dev/zero") && e.contains("character device"),
            "{e}"
        );
        let dir = scratch("input-dir");
        let e = read_text(&dir, "--x", 10).unwrap_err().to_string();
        assert!(e.contains("a folder"), "{e}");
        let e = read_text(&dir.join("none"), "--x", 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--x") && e.contains("none"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_stream_bounds_hold_whatever_the_length_says() {
        let mut r = Bounded::new(
            std::io::repeat(b'a'),
            Path::new("z"),
            "--x",
            1 << 20,
            Some(64),
        );
        let e = std::io::copy(&mut r, &mut std::io::sink()).unwrap_err();
        assert!(e.to_string().contains("a line longer than 64 bytes"), "{e}");
        let mut r = Bounded::new(
            std::io::repeat(b'\n'),
            Path::new("z"),
            "--x",
            1000,
            Some(64),
        );
        let e = std::io::copy(&mut r, &mut std::io::sink()).unwrap_err();
        assert!(
            e.to_string().contains("--x z: longer than 1000 bytes"),
            "{e}"
        );
        let mut r = Bounded::new(&b"ab\ncd\n"[..], Path::new("z"), "--x", 6, Some(2));
        let mut s = String::new();
        r.read_to_string(&mut s).unwrap();
        assert_eq!(s, "ab\ncd\n");
    }
}
