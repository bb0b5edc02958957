//! The numbers the paper prints, transcribed once in `data/paper-numbers.toml` and embedded here so that
//! tests and reports can cite them without a copy of the paper beside the repository.

/// The text of `data/paper-numbers.toml`.
pub const PAPER_NUMBERS_TOML: &str = include_str!("../data/paper-numbers.toml");

/// The parsed table of the paper's numbers.
pub fn numbers() -> toml::Table {
    PAPER_NUMBERS_TOML
        .parse::<toml::Table>()
        .expect("data/paper-numbers.toml is valid TOML (checked by a test)")
}

/// One number of the table by its dotted path, e.g. `"section_iv.design.pppi.kv"`.
pub fn number(path: &str) -> Option<f64> {
    let table = numbers();
    let mut value: &toml::Value = table.get(path.split('.').next()?)?;
    for key in path.split('.').skip(1) {
        value = value.get(key)?;
    }
    value
        .as_float()
        .or_else(|| value.as_integer().map(|i| i as f64))
}

#[cfg(test)]
mod tests {
    #[test]
    fn table_parses_and_has_the_design_numbers() {
        assert_eq!(super::number("section_iv.design.pppi.xr"), Some(1000.0));
        assert_eq!(super::number("section_v.robot.gear_ratio"), Some(10.0));
        assert_eq!(
            super::number("section_v.robot.encoder_counts_per_rev"),
            Some(10000.0)
        );
        assert_eq!(super::number("section_iv.no.such"), None);
    }
}
