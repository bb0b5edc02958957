//! `deltaloop bench network`: the boards on two network namespaces over UDP, the delay law checked. As
//! root (CI runs as root) a short bench gives the keys with numbers where numbers must be and
//! leaves no namespace behind; elsewhere that test says why it skips. Bad flags are named before
//! anything runs, as root or not. No timing is asserted.

mod common;

use serde_json::Value;

/// The namespaces `ip netns list` shows (empty without `ip`).
fn namespaces() -> Vec<String> {
    std::process::Command::new("ip")
        .args(["netns", "list"])
        .output()
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .filter_map(|l| l.split_whitespace().next().map(String::from))
                .filter(|n| n.starts_with("deltaloop-"))
                .collect()
        })
        .unwrap_or_default()
}

fn root_with_ip() -> Option<&'static str> {
    // SAFETY: geteuid takes nothing and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        return Some("not root");
    }
    if std::process::Command::new("ip").arg("-V").output().is_err() {
        return Some("no `ip` (iproute2)");
    }
    None
}

#[test]
fn a_short_bench_has_the_keys_and_leaves_no_namespace() {
    if let Some(why) = root_with_ip() {
        eprintln!("skipped: {why}: bench network needs root and iproute2");
        let (ok, _, err) = common::deltaloop(&["bench", "network", "--runs", "1"]);
        assert!(!ok, "bench network ran without root or ip");
        assert!(err.contains("root") || err.contains("iproute2"), "{err}");
        return;
    }
    let _serial = common::serial();
    let mine = |v: &[String]| {
        let me = format!("deltaloop-{}-", std::process::id());
        v.iter().filter(|n| !n.starts_with(&me)).count()
    };
    let before = namespaces();
    let (ok, out, err) = common::deltaloop(&[
        "bench",
        "network",
        "--delay-us",
        "0,100",
        "--runs",
        "1",
        "--cycles",
        "150",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).expect("one JSON object");
    let settings = v["settings"].as_array().expect("settings");
    assert_eq!(settings.len(), 2);
    for (s, delay) in settings.iter().zip([0.0, 100.0]) {
        assert_eq!(s["delay_us"].as_f64(), Some(delay), "{s}");
        for key in ["error_network_counts", "error_study_counts"] {
            assert!(s[key].as_f64().is_some_and(f64::is_finite), "{key}: {s}");
        }
        // measured figures: a number, or null when a busy machine let the one run latch nothing (no
        // hop, no sample-to-latch delay to measure); never anything else
        for key in ["measured_one_way_us", "delay_periods"] {
            assert!(
                s[key].is_null() || s[key].as_f64().is_some_and(f64::is_finite),
                "{key}: {s}"
            );
        }
        for key in ["stable_network", "stable_study"] {
            assert!(s[key].is_boolean(), "{key}: {s}");
        }
        // null where the study found no limit, a number where it did (and then the two verdicts)
        match s["xr_limit_study"].as_f64() {
            Some(x) => {
                assert!(x > 0.0, "{s}");
                assert!(s["stable_network_at_0_8"].is_boolean(), "{s}");
                assert!(s["stable_network_at_1_25"].is_boolean(), "{s}");
            }
            None => assert!(s["xr_limit_study"].is_null(), "{s}"),
        }
        for key in [
            "measured_one_way_us_ci95",
            "delay_periods_ci95",
            "error_network_counts_ci95",
        ] {
            assert_eq!(s[key].as_array().map(Vec::len), Some(2), "{key}: {s}");
        }
        // the delay stage's delay is in the measured one-way hop (one clock: exact)
        if let Some(m) = s["measured_one_way_us"].as_f64() {
            assert!(m >= delay, "{s}");
        }
    }
    assert!(v["zero_delay_error_ratio"].is_number(), "{v}");
    assert!(v["median_miss_ratio"].is_number(), "{v}");
    let after = namespaces();
    assert!(
        !after
            .iter()
            .any(|n| n.contains(&format!("-{}-", std::process::id()))),
        "{after:?}"
    );
    assert!(mine(&after) <= mine(&before), "a namespace left: {after:?}");
}

#[test]
fn bad_delays_and_losses_are_named_before_the_run() {
    // one at a time with the bench above, whose namespaces would show here
    let _serial = common::serial();
    let before = namespaces();
    for (args, want) in [
        (["--delay-us", "-5"], "--delay-us -5"),
        (["--delay-us", "2000000"], "--delay-us 2000000"),
        (["--loss", "0.9"], "--loss 0.9"),
        (["--loss", "NaN"], "--loss NaN"),
        (["--runs", "0"], "--runs 0"),
    ] {
        let mut all = vec!["bench", "network"];
        all.extend_from_slice(&args);
        let (ok, _, err) = common::deltaloop(&all);
        assert!(!ok, "{args:?} ran");
        assert!(
            err.contains(want) && err.contains("range"),
            "{args:?}: {err}"
        );
    }
    // a round trip the D/A watchdog does not allow: both named
    let (ok, _, err) = common::deltaloop(&["bench", "network", "--delay-us", "0,400000"]);
    assert!(!ok);
    assert!(
        err.contains("--delay-us 400000") && err.contains("watchdog"),
        "{err}"
    );
    assert_eq!(namespaces(), before, "a refusal touched the namespaces");
}

#[test]
fn ctrl_c_removes_the_namespaces() {
    if let Some(why) = root_with_ip() {
        eprintln!("skipped: {why}: bench network needs root and iproute2");
        return;
    }
    let _serial = common::serial();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(["bench", "network", "--runs", "100", "--json"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("deltaloop starts");
    let theirs = format!("deltaloop-{}-", child.id());
    let start = std::time::Instant::now();
    while !namespaces().iter().any(|n| n.starts_with(&theirs)) {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(60),
            "no namespace appeared"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: kill with a pid this test started and SIGINT.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        out.stdout.is_empty(),
        "an interrupted bench printed a report"
    );
    assert!(
        !namespaces().iter().any(|n| n.starts_with(&theirs)),
        "{:?}",
        namespaces()
    );
}
