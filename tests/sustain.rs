//! `bench min-ts --sustain N` (issue 22, section 2): its bad input is refused before anything runs, naming
//! the value and its bounds, and the answer's key is there when asked (a number, or null with the reason),
//! absent when not.

mod common;

use serde_json::Value;

/// `--sustain` out of [1000, 1e7] is refused, naming the value and the bound, before any run.
#[test]
fn a_sustain_out_of_its_bounds_is_refused_naming_it() {
    for (n, bound) in [("999", "1000"), ("10000001", "10000000"), ("0", "1000")] {
        let (ok, _, err) = common::deltaloop(&[common::SMALL_MIN_TS, &["--sustain", n]].concat());
        assert!(!ok, "--sustain {n} ran");
        assert!(
            err.contains(&format!("--sustain {n}")) && err.contains(bound),
            "--sustain {n}: {err}"
        );
        assert!(
            !err.contains("noise floor"),
            "it ran before refusing: {err}"
        );
    }
    let (ok, _, err) = common::deltaloop(&[common::SMALL_MIN_TS, &["--sustain", "many"]].concat());
    assert!(!ok && err.contains("many"), "{err}");
}

/// Asked, every result has `sustained_min_ts_s` (a Ts within the search's range, or null with a reason)
/// and the probes of its search, whose full-length runs are N periods; the settings echo N. Not asked,
/// the keys are absent.
#[test]
fn the_sustained_answer_is_there_when_asked_and_only_then() {
    let _g = common::serial();
    let (ok, out, err) = common::deltaloop(
        &[
            common::SMALL_MIN_TS,
            &["--sustain", "1000", "--rounds", "1", "--no-plain"],
        ]
        .concat(),
    );
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    assert_eq!(v["settings"]["sustain"], 1000, "{}", v["settings"]);
    let results = v["results"].as_array().expect("results");
    assert!(!results.is_empty());
    for r in results {
        let obj = r.as_object().unwrap();
        assert!(obj.contains_key("sustained_min_ts_s"), "{r}");
        match r["sustained_min_ts_s"].as_f64() {
            Some(ts) => assert!(ts > 0.0 && ts <= 200e-6 * 1.06, "{ts}"),
            None => assert!(r["sustained_none_reason"].is_string(), "{r}"),
        }
        let probes = r["sustained_probes"].as_array().expect("its probes");
        assert!(!probes.is_empty());
        for p in probes.iter().filter(|p| p["full"] == true) {
            assert_eq!(p["cycles"], 1000, "{p}");
        }
    }
    let (ok, out, err) =
        common::deltaloop(&[common::SMALL_MIN_TS, &["--rounds", "1", "--no-plain"]].concat());
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    assert!(v["settings"]["sustain"].is_null());
    for r in v["results"].as_array().unwrap() {
        let obj = r.as_object().unwrap();
        for k in [
            "sustained_min_ts_s",
            "sustained_probes",
            "sustained_none_reason",
        ] {
            assert!(!obj.contains_key(k), "{k} without --sustain: {r}");
        }
    }
}
