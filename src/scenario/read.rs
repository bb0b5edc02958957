//! Reading a scenario file.

use std::path::Path;

use super::checks::check_one_length;
use super::data::*;
use super::error::ScenarioError;

type Result<T> = std::result::Result<T, ScenarioError>;

impl Scenario {
    /// Reads a scenario file.
    ///
    /// # Errors
    /// The file is not a regular file, cannot be read or is longer than [`MAX_SCENARIO_BYTES`]
    /// ([`crate::input`]), or its TOML is invalid or has unknown keys (the message names them).
    pub fn from_file(path: &Path) -> Result<Scenario> {
        let text = crate::input::read_text(path, "--scenario", MAX_SCENARIO_BYTES)?;
        Scenario::from_toml_str(&text, path.parent().unwrap_or(Path::new(".")))
            .and_then(|s| check_one_length(&text).map(|()| s))
            .map_err(|e| ScenarioError::File {
                path: path.to_path_buf(),
                source: Box::new(e),
            })
    }

    /// Parses a scenario's TOML text; a relative `robot.params_file` is taken from `dir`.
    ///
    /// # Errors
    /// Invalid TOML, unknown keys or values of the wrong type (the message names them).
    pub fn from_toml_str(text: &str, dir: &Path) -> Result<Scenario> {
        let mut s: Scenario = toml::from_str(text)?;
        // The common law's keys sit flattened in [control]; serde fills the ones a file leaves out from
        // `JointLaw::default()` (none), not from the main job's law: merge them over it here.
        s.control.law = s.control.law.over(&ControlSection::default().law);
        if let Some(p) = &s.robot.params_file {
            if p.is_relative() {
                s.robot.params_file = Some(dir.join(p));
            }
        }
        Ok(s)
    }
}
