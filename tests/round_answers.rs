//! `bench min-ts`'s round answers (issue 22, section 1: the answers as medians over rounds): by default
//! every result carries each answer's per-round values, on the R20 grid over the search's range, and
//! the headline answer is their median with its interval; with `--no-round-answers` the keys are absent
//! and the headline is the search's. Behaviour only: a busy machine may find no answer, and then the key
//! is null.

mod common;

use serde_json::Value;

/// Whether `ts_s` is a point of the R20 grid: 1 us x 10^(k/20), rounded to the nanosecond.
fn on_the_grid(ts_s: f64) -> bool {
    let ns = (ts_s * 1e9).round();
    let k = (20.0 * (ns / 1_000.0).log10()).round();
    (1_000.0 * 10f64.powf(k / 20.0)).round() == ns
}

/// The per-round values of one answer, checked against its statistic and the headline: as many values as
/// rounds, each on the grid within its span (or the raw answer, for the loop-bound one) or null,
/// `found_in` counting the numbers, the interval around the median, the headline the median.
fn check(r: &Value, key: &str, answer: &str, rounds: usize) {
    let obj = r.as_object().unwrap();
    assert!(obj.contains_key(key), "{key} by default but absent: {r}");
    let a = &r[key];
    if a.is_null() {
        // no grid point below the raw answer (the loop-bound grid's cap)
        assert_eq!(answer, "loop_bound_min_ts_s", "{r}");
        return;
    }
    let per: Vec<Option<f64>> = a["per_round_s"]
        .as_array()
        .expect("per_round_s")
        .iter()
        .map(Value::as_f64)
        .collect();
    assert_eq!(per.len(), rounds, "{a}");
    assert_eq!(a["rounds"], rounds, "{a}");
    let found = per.iter().flatten().count();
    assert_eq!(a["found_in"], found, "{a}");
    let (lo_g, hi_g) = (
        a["grid_s"][0].as_f64().unwrap(),
        a["grid_s"][1].as_f64().unwrap(),
    );
    // the search's whole range (SMALL_MIN_TS: 200 ns to --max-ts 200 us), whatever the search found:
    // its first point 200 ns, its last at most 200 us and, for the loop-bound grid, at most the raw
    // answer
    let raw = r["min_ts_s"].as_f64();
    assert!((lo_g - 200e-9).abs() < 1e-15, "{a}");
    assert!(on_the_grid(hi_g) && hi_g <= 200e-6 * (1.0 + 1e-9), "{a}");
    if let (Some(x), "loop_bound_min_ts_s") = (raw, answer) {
        assert!(
            hi_g <= x * (1.0 + 1e-9),
            "the loop-bound grid above the raw answer: {a}"
        );
    } else {
        assert!(hi_g > 200e-6 / 1.13, "{a}");
    }
    for v in per.iter().flatten() {
        let is_raw = raw.is_some_and(|x| (x - v).abs() < 1e-12) && answer == "loop_bound_min_ts_s";
        assert!(
            is_raw || (on_the_grid(*v) && *v >= lo_g * (1.0 - 1e-9) && *v <= hi_g * (1.0 + 1e-9)),
            "{v} is neither on the grid within [{lo_g}, {hi_g}] nor the raw answer: {a}"
        );
    }
    let at_low = per
        .iter()
        .flatten()
        .filter(|v| (**v - lo_g).abs() < 1e-12)
        .count();
    assert_eq!(a["at_low_end"], at_low, "{a}");
    assert_eq!(
        r[answer], a["median_s"],
        "the headline is the rounds' median: {r}"
    );
    if let Some(m) = a["median_s"].as_f64() {
        let lo = a["ci95_s"][0]
            .as_f64()
            .expect("a finite median has a finite low end");
        assert!(lo <= m, "{a}");
        if let Some(hi) = a["ci95_s"][1].as_f64() {
            assert!(m <= hi, "{a}");
        }
        assert_eq!(r[format!("{answer}_ci95")], a["ci95_s"], "{r}");
        assert!(
            found * 2 >= rounds,
            "a median though most rounds found none: {a}"
        );
    }
}

#[test]
fn the_round_answers_are_the_default_and_off_when_asked() {
    let _g = common::serial();
    let (ok, out, err) =
        common::deltaloop(&[common::SMALL_MIN_TS, &["--rounds", "2", "--no-plain"]].concat());
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    let results = v["results"].as_array().expect("results");
    assert!(!results.is_empty());
    for r in results {
        check(r, "round_loop_bound_min_ts", "loop_bound_min_ts_s", 2);
        check(r, "round_min_ts_over_floor", "min_ts_over_floor_s", 2);
        // each round's figures carry the round's own values (null where none)
        for round in r["rounds"].as_array().unwrap() {
            let o = round.as_object().unwrap();
            assert!(o.contains_key("loop_bound_min_ts_s") && o.contains_key("min_ts_over_floor_s"));
        }
        // the loop-bound answer is never above the raw one
        if let (Some(raw), Some(lb)) = (r["min_ts_s"].as_f64(), r["loop_bound_min_ts_s"].as_f64()) {
            assert!(lb <= raw, "{r}");
        }
    }
    let (ok, out, err) = common::deltaloop(
        &[
            common::SMALL_MIN_TS,
            &["--rounds", "1", "--no-plain", "--no-round-answers"],
        ]
        .concat(),
    );
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    for r in v["results"].as_array().unwrap() {
        let obj = r.as_object().unwrap();
        for k in [
            "round_loop_bound_min_ts",
            "round_min_ts_over_floor",
            "loop_bound_min_ts_s_ci95",
        ] {
            assert!(!obj.contains_key(k), "{k} with --no-round-answers: {r}");
        }
        // the headline is the search's answer
        assert_eq!(
            r["loop_bound_min_ts_s"], r["search_loop_bound_min_ts_s"],
            "{r}"
        );
        assert_eq!(
            r["min_ts_over_floor_s"], r["search_min_ts_over_floor_s"],
            "{r}"
        );
    }
    // the old flag is still accepted; with the new one it is refused
    let (ok, _, err) = common::deltaloop(
        &[
            &["bench", "min-ts", "--round-answers", "--no-round-answers"][..],
            &["--noise-only"],
        ]
        .concat(),
    );
    assert!(!ok && err.contains("--no-round-answers"), "{err}");
}
