//! How a scenario's errors name a key, and the one key that needs its own reader.

use serde::Deserialize;

/// A scenario key as the scenario file writes it, for errors: `"loop.ts_s = "`.
pub fn key_name(key: &'static str) -> String {
    format!("{key} = ")
}

/// `trajectory.moving`: an array of exactly three flags, one per joint. (serde's `[bool; 3]` reads the
/// first three of a longer array and drops the rest; a shorter one it refuses without saying which key.)
pub fn three_joints<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[bool; 3], D::Error> {
    let flags = Vec::<bool>::deserialize(d)?;
    let n = flags.len();
    flags.try_into().map_err(|_| {
        serde::de::Error::custom(format!(
            "trajectory.moving has {n} entries: it must have exactly 3 (one per joint)"
        ))
    })
}
