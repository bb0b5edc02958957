//! User-named input files that are not what they should be: `/dev/zero` (a character device with no end),
//! a FIFO (whose open blocks until a writer comes), and regular files longer than the input's bound. Each
//! of `--scenario`, `--config`, `--replay`, `--plant replay:FILE`, `study ts-curve --from-run/--from-bench`
//! and `study merge` must be refused at once, exit 2 and name the path (`src/input.rs`). The binary runs
//! under a 30 s deadline: a test that would hang is killed and fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// A fresh scratch folder, unique to this test process and call.
fn scratch(name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "deltaloop-input-files-{name}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A FIFO in a fresh scratch folder.
fn fifo(name: &str) -> PathBuf {
    let p = scratch(name).join("pipe");
    let st = Command::new("mkfifo")
        .arg(&p)
        .status()
        .expect("mkfifo runs");
    assert!(st.success(), "mkfifo {}", p.display());
    p
}

/// A sparse regular file of `len` bytes (no data written).
fn sparse(name: &str, file: &str, len: u64) -> PathBuf {
    let p = scratch(name).join(file);
    std::fs::File::create(&p).unwrap().set_len(len).unwrap();
    p
}

/// Runs the binary on `args` in `cwd`, output into files (a full pipe cannot stall it), polled with a
/// 30 s deadline past which it is killed and the test fails. Returns the exit code and stderr.
fn run(args: &[String]) -> (Option<i32>, String) {
    run_with_stdout(args, None)
}

/// [`run`], its standard output into `stdout` if given (`/dev/full`, say).
fn run_with_stdout(args: &[String], stdout: Option<std::fs::File>) -> (Option<i32>, String) {
    let dir = scratch("out");
    let err = dir.join("stderr");
    let stdout = stdout.unwrap_or_else(|| std::fs::File::create(dir.join("stdout")).unwrap());
    let mut child = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(args)
        .current_dir(&dir)
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("the binary starts");
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?}: still running after 30 s (killed)");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stderr = std::fs::read_to_string(&err).unwrap_or_default();
    let _ = std::fs::remove_dir_all(&dir);
    (status.code(), stderr)
}

/// The command lines that read `file` as each kind of input, with the flag each names.
fn readers(file: &Path) -> Vec<(&'static str, Vec<String>)> {
    let f = file.display().to_string();
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    vec![
        (
            "--scenario",
            v(&[
                "run",
                "--mode",
                "lockstep",
                "--cycles",
                "100",
                "--scenario",
                &f,
            ]),
        ),
        (
            "--config",
            v(&[
                "run", "--mode", "lockstep", "--cycles", "100", "--config", &f,
            ]),
        ),
        ("--replay", v(&["run", "--replay", &f])),
        (
            "--plant replay:",
            v(&[
                "run",
                "--mode",
                "lockstep",
                "--cycles",
                "2000",
                "--plant",
                &format!("replay:{f}"),
            ]),
        ),
        (
            "--plant replay:",
            v(&[
                "budget",
                "--cycles",
                "2000",
                "--plant",
                &format!("replay:{f}"),
            ]),
        ),
        ("--from-run", v(&["study", "ts-curve", "--from-run", &f])),
        (
            "--from-bench",
            v(&["study", "ts-curve", "--from-bench", &f]),
        ),
        ("study merge", v(&["study", "merge", &f])),
    ]
}

/// Every reader refuses `file` quickly with exit 2, naming the flag, the path and `what` it is.
fn all_refuse(file: &Path, what: &str) {
    let mut failures = Vec::new();
    for (flag, args) in readers(file) {
        let (code, err) = run(&args);
        if code != Some(2) {
            failures.push(format!("{args:?}: exit {code:?}, not 2: {err}"));
        } else if !err.contains(&file.display().to_string()) || !err.contains(flag) {
            failures.push(format!(
                "{args:?}: the error names neither {flag} nor the path: {err}"
            ));
        } else if !err.contains(what) {
            failures.push(format!("{args:?}: the error does not say {what:?}: {err}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `/dev/zero` used to be read without end (24 GB and the OOM killer for the study inputs, a hang for the
/// counts replay).
#[test]
fn dev_zero_is_refused_as_every_input() {
    all_refuse(
        Path::new("/dev/zero"),
        "a character device, not a regular file",
    );
}

/// A FIFO used to block the open for ever (no writer ever comes).
#[test]
fn a_fifo_is_refused_as_every_input_without_blocking() {
    let p = fifo("fifo");
    all_refuse(&p, "a FIFO");
    let _ = std::fs::remove_dir_all(p.parent().unwrap());
}

/// A folder is refused by what it is, too.
#[test]
fn a_directory_is_refused_as_every_input() {
    let d = scratch("dir");
    all_refuse(&d, "a folder");
    let _ = std::fs::remove_dir_all(&d);
}

/// `plant --config` reads the parameter file in the sim crate: a FIFO there is refused before the open.
#[test]
fn plant_config_fifo_is_refused_without_blocking() {
    let p = fifo("plant-config");
    let dir = p.parent().unwrap();
    let csv = dir.join("c.csv");
    std::fs::write(&csv, "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0.1,0.1,0.1\n").unwrap();
    let args: Vec<String> = [
        "plant".as_ref(),
        "--input".as_ref(),
        csv.as_os_str(),
        "--config".as_ref(),
        p.as_os_str(),
        "--out".as_ref(),
        dir.join("o.csv").as_os_str(),
    ]
    .iter()
    .map(|s: &&std::ffi::OsStr| s.to_string_lossy().into_owned())
    .collect();
    let (code, err) = run(&args);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&p.display().to_string()) && err.contains("not a regular file"),
        "{err}"
    );
    assert!(!dir.join("o.csv").exists());
    let _ = std::fs::remove_dir_all(dir);
}

/// The command line that reads a file, from its path.
type Args = fn(&str) -> Vec<String>;

/// Regular files one byte over each input's bound are refused by their length, naming the path, the
/// bound and the flag (sparse: nothing is written, and nothing is read past the metadata).
#[test]
fn files_past_the_bound_are_refused_by_length() {
    let cases: [(&str, u64, &str, Args); 5] = [
        (
            "scenario",
            deltaloop::scenario::MAX_SCENARIO_BYTES,
            "--scenario",
            |f| {
                ["run", "--mode", "lockstep", "--scenario", f]
                    .map(String::from)
                    .to_vec()
            },
        ),
        (
            "config",
            deltaloop_sim::delta::params::MAX_FILE_BYTES,
            "--config",
            |f| {
                ["run", "--mode", "lockstep", "--config", f]
                    .map(String::from)
                    .to_vec()
            },
        ),
        (
            "counts",
            deltaloop::runtime::capture::counts_replay::MAX_REPLAY_BYTES,
            "--plant replay:",
            |f| {
                vec![
                    "run".into(),
                    "--mode".into(),
                    "lockstep".into(),
                    "--plant".into(),
                    format!("replay:{f}"),
                ]
            },
        ),
        (
            "from-run",
            deltaloop::cli::study::MAX_STUDY_JSON_BYTES,
            "--from-run",
            |f| {
                ["study", "ts-curve", "--from-run", f]
                    .map(String::from)
                    .to_vec()
            },
        ),
        (
            "merge",
            deltaloop::cli::study::MAX_STUDY_JSON_BYTES,
            "study merge",
            |f| ["study", "merge", f].map(String::from).to_vec(),
        ),
    ];
    let mut failures = Vec::new();
    for (name, max, flag, args) in cases {
        let p = sparse(name, "big", max + 1);
        let f = p.display().to_string();
        let (code, err) = run(&args(&f));
        let want = format!("longer than {max} bytes");
        if code != Some(2) || !err.contains(&f) || !err.contains(flag) || !err.contains(&want) {
            failures.push(format!(
                "{name}: exit {code:?}, wanted 2 and {f}, {flag}, {want:?}: {err}"
            ));
        }
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A counts replay with no newline is refused at the line bound, not buffered whole.
#[test]
fn a_counts_replay_line_past_the_bound_is_refused() {
    let max = deltaloop::runtime::capture::counts_replay::MAX_REPLAY_LINE_BYTES;
    let dir = scratch("long-line");
    let p = dir.join("trace.csv");
    std::fs::write(&p, vec![b'a'; max as usize + 10]).unwrap();
    let f = p.display().to_string();
    let (code, err) = run(&[
        "run".into(),
        "--mode".into(),
        "lockstep".into(),
        "--cycles".into(),
        "100".into(),
        "--plant".into(),
        format!("replay:{f}"),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&f) && err.contains(&format!("a line longer than {max} bytes")),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The files of a folder, by name, with their bytes.
fn folder_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let bytes = std::fs::read(e.path()).unwrap();
            (e.file_name().to_string_lossy().into_owned(), bytes)
        })
        .collect();
    files.sort();
    files
}

/// Two deltaloops writing one `--out` folder at once interleaved their renames: once in 36 tries,
/// report.json said 2100 cycles and trace.csv held 2400 rows. The folder is now locked while a command
/// writes into it: with the lock held (here by the test, as another deltaloop would), every command that
/// writes an `--out` folder is refused at once, naming the folder, and the set already there is left as
/// it was; once the lock is released the next run writes its whole set.
#[test]
fn a_second_writer_of_an_out_folder_is_refused_and_the_set_there_is_kept() {
    let dir = scratch("out-lock");
    let out = dir.join("out");
    let o = out.display().to_string();
    let rec = dir.join("run.rec").display().to_string();
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let lockstep =
        |cycles: &str| v(&["run", "--mode", "lockstep", "--cycles", cycles, "--out", &o]);
    let (code, err) = run(&[lockstep("300"), v(&["--record", &rec])].concat());
    assert_eq!(code, Some(0), "{err}");
    let first = folder_files(&out);
    assert_eq!(first.len(), 3, "{first:?}");
    let held = std::fs::File::open(&out).unwrap();
    held.try_lock().expect("the test takes the folder's lock");
    for args in [
        lockstep("400"),
        v(&["run", "--replay", &rec, "--out", &o]),
        v(&["joint", "--duration", "0.05", "--out", &o]),
        // the long ones lock before their runs too: refused now, not after minutes of work
        v(&["study", "section-v", "--out", &o]),
        v(&[
            "study",
            "ts-curve",
            "--ts",
            "1e-3",
            "--no-svf-sweep",
            "--out",
            &o,
        ]),
        v(&["study", "robustness", "--out", &o]),
        v(&["bench", "min-ts", "--quick", "--out", &o]),
    ] {
        let started = Instant::now();
        let (code, err) = run(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(
            err.contains(&format!("--out {o}")) && err.contains("another deltaloop holds"),
            "{args:?}: {err}"
        );
        // refused before its work, not when it comes to write
        assert!(started.elapsed() < Duration::from_secs(10), "{args:?}");
        assert!(folder_files(&out) == first, "{args:?}: the set changed");
    }
    drop(held);
    let (code, err) = run(&lockstep("400"));
    assert_eq!(code, Some(0), "{err}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["cycles"], 400);
    let rows = std::fs::read_to_string(out.join("trace.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 401, "a header and a row per period");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A full disk on standard output (`deltaloop run --cycles 1000 > /dev/full`) panicked in `println!`
/// (exit 101, "failed printing to stdout"): every command that prints now ends with one line naming the
/// failed write, and exit 2.
#[test]
fn a_full_disk_on_standard_output_is_an_error_not_a_panic() {
    let dir = scratch("dev-full");
    let rec = dir.join("run.rec").display().to_string();
    let words = |s: &str| s.split_whitespace().map(String::from).collect::<Vec<_>>();
    let lockstep = "run --mode lockstep --cycles 1000";
    let (code, err) = run(&words(&format!("{lockstep} --record {rec}")));
    assert_eq!(code, Some(0), "{err}");
    let cases = [
        words(lockstep),
        words(&format!("{lockstep} --json")),
        words(&format!("run --replay {rec}")),
        words("design ppi --km 4.03 --tm 0.0172 --wn 200 --zeta 0.7"),
        words("margins --scheme ppi --km 4.03 --tm 0.0172 --kp 24.3 --kv 6 --tv 0.0172 --no-plots"),
        words("--help"),
    ];
    let mut failures = Vec::new();
    for args in cases {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .expect("/dev/full opens");
        let (code, err) = run_with_stdout(&args, Some(full));
        let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error")).collect();
        if code != Some(2)
            || err.contains("panicked")
            || errors != ["error: writing standard output: No space left on device (os error 28)"]
        {
            failures.push(format!("{args:?}: exit {code:?}: {err}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A file system without locks (an NFS mount with no lock manager gives ENOLCK to every `flock`; here a
/// preloaded `flock` does, compiled with the C compiler cargo links with): the `--out` folder cannot be
/// locked, and the run goes on, says so once on standard error, and writes its whole set. A lock that
/// fails for another reason (EIO) still refuses the folder, naming it, and writes nothing.
#[test]
fn a_file_system_without_locks_is_written_unlocked_with_a_warning() {
    let dir = scratch("no-locks");
    let shim = |errno: &str| {
        let src = dir.join(format!("flock-{errno}.c"));
        let lib = dir.join(format!("flock-{errno}.so"));
        std::fs::write(
            &src,
            format!("#include <errno.h>\nint flock(int fd, int op) {{ (void)fd; (void)op; errno = {errno}; return -1; }}\n"),
        )
        .unwrap();
        let st = Command::new("cc")
            .args(["-shared", "-fPIC", "-o"])
            .arg(&lib)
            .arg(&src)
            .status()
            .expect("cc (the linker cargo uses) runs");
        assert!(st.success(), "cc {}", src.display());
        lib
    };
    let lockstep = |lib: &Path, out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_deltaloop"))
            .args(["run", "--mode", "lockstep", "--cycles", "1000", "--out"])
            .arg(out)
            .env("LD_PRELOAD", lib)
            .stdin(Stdio::null())
            .output()
            .expect("the binary starts")
    };
    let out = dir.join("out");
    let o = lockstep(&shim("ENOLCK"), &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let warning = format!(
        "warning: --out {}: this file system cannot lock the folder (No locks available (os error 37))",
        out.display()
    );
    assert_eq!(err.matches(&warning).count(), 1, "{err}");
    let names: Vec<String> = folder_files(&out).into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, ["report.json", "trace.csv", "tracking.svg"]);
    let refused = dir.join("refused");
    let o = lockstep(&shim("EIO"), &refused);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "--out {}: cannot lock the folder against another deltaloop writing into it: Input/output error",
            refused.display()
        )),
        "{err}"
    );
    assert!(folder_files(&refused).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}
