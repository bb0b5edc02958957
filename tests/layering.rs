//! Library code returns typed errors (docs/design.md, "Errors"): `anyhow` only in the command line
//! (`src/cli/`, `src/main.rs`), and no `Result<_, String>` (nor `type Err = String`) anywhere in a crate's
//! `src/` outside it. This test reads the sources and names every file and line that breaks the rule, so
//! that it does not come back. (Import circles have their own check, `.ci/modcycles.py`.)

use std::path::{Path, PathBuf};

/// What a line of library code must not hold: `anyhow` as a word, `Result<..., String>`, a `FromStr`
/// whose error is a `String`. Comments are not code: the text from `//` on is left out.
fn offences(text: &str) -> Vec<(usize, &'static str)> {
    let mut found = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let word = |w: &str| {
            code.match_indices(w).any(|(at, _)| {
                let before = code[..at].chars().next_back();
                let after = code[at + w.len()..].chars().next();
                let part = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
                !part(before) && !part(after)
            })
        };
        if word("anyhow") {
            found.push((i + 1, "anyhow outside src/cli and src/main.rs"));
        }
        let compact: String = code.chars().filter(|c| !c.is_whitespace()).collect();
        if compact.contains("Result<")
            && (compact.contains(",String>") || compact.contains(",&'staticstr>"))
        {
            found.push((i + 1, "a Result whose error is a String"));
        }
        if compact.contains("typeErr=String;") {
            found.push((i + 1, "a FromStr whose error is a String"));
        }
    }
    found
}

/// Every `.rs` file under `dir`, sorted.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn library_code_returns_typed_errors() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cli = root.join("src/cli");
    let main = root.join("src/main.rs");
    let mut bad = Vec::new();
    let mut files = 0;
    for krate in ["src", "number/src", "nodes/src", "channels/src", "sim/src"] {
        for path in sources(&root.join(krate)) {
            if path.starts_with(&cli) || path == main {
                continue;
            }
            files += 1;
            let text = std::fs::read_to_string(&path).unwrap();
            for (line, what) in offences(&text) {
                let shown = path.strip_prefix(root).unwrap_or(&path).display();
                bad.push(format!("{shown}:{line}: {what}"));
            }
        }
    }
    assert!(
        files > 100,
        "only {files} source files found under {}",
        root.display()
    );
    assert!(
        bad.is_empty(),
        "library code returns typed errors (a thiserror enum of its room), anyhow only in src/cli \
         and src/main.rs:\n{}",
        bad.join("\n")
    );
}

/// The check itself: it finds what it looks for, and not in comments or inside longer words.
#[test]
fn the_check_finds_anyhow_and_string_errors_but_not_comments() {
    let text = "use anyhow::Result;\n\
                // anyhow in a comment\n\
                fn f() -> Result<(), String> { todo!() }\n\
                let not_anyhow_x = 1;\n\
                fn g() -> std::result::Result<u8, String> { todo!() }\n\
                type Err = String;\n\
                fn h() -> Result<(), MyError> { Ok(()) } // Result<(), String> before\n\
                x.map_err(anyhow::Error::from)\n";
    let lines: Vec<usize> = offences(text).into_iter().map(|(l, _)| l).collect();
    assert_eq!(lines, [1, 3, 5, 6, 8]);
}
