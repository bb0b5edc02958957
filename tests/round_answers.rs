//! `bench min-ts --round-answers` (issue 22, section 1: the answers as medians over rounds): asked, every
//! result carries each answer's per-round values, their median and interval, consistent with each other
//! and with the search's answer; not asked, the keys are absent. Behaviour only: a busy machine may find
//! no answer, and then the key is null.

mod common;

use serde_json::Value;

/// The per-round values of one answer, checked against its statistic: as many values as rounds, each
/// positive and finite or null, `found_in` counting the numbers, the interval around the median.
fn check(r: &Value, key: &str, answer: &str, rounds: usize) {
    let obj = r.as_object().unwrap();
    assert!(obj.contains_key(key), "{key} asked but absent: {r}");
    if r[answer].is_null() {
        assert!(
            r[key].is_null(),
            "{key} without a search answer to start from: {r}"
        );
        return;
    }
    let a = &r[key];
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
    for v in per.iter().flatten() {
        assert!(
            v.is_finite() && *v > 0.0 && *v <= 200e-6 * 1.4,
            "{v} in {a}"
        );
    }
    if let Some(m) = a["median_s"].as_f64() {
        let lo = a["ci95_s"][0]
            .as_f64()
            .expect("a finite median has a finite low end");
        assert!(lo <= m, "{a}");
        if let Some(hi) = a["ci95_s"][1].as_f64() {
            assert!(m <= hi, "{a}");
        }
        assert!(
            found * 2 >= rounds,
            "a median though most rounds found none: {a}"
        );
    }
}

#[test]
fn the_round_answers_are_there_when_asked_and_only_then() {
    let _g = common::serial();
    let (ok, out, err) = common::deltaloop(
        &[
            common::SMALL_MIN_TS,
            &["--round-answers", "--rounds", "2", "--no-plain"],
        ]
        .concat(),
    );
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
    }
    let (ok, out, err) =
        common::deltaloop(&[common::SMALL_MIN_TS, &["--rounds", "1", "--no-plain"]].concat());
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    for r in v["results"].as_array().unwrap() {
        let obj = r.as_object().unwrap();
        for k in ["round_loop_bound_min_ts", "round_min_ts_over_floor"] {
            assert!(!obj.contains_key(k), "{k} without --round-answers: {r}");
        }
    }
}
