//! `--shard K/N` and `deltaloop study merge`: a sweep splits into N shards the way `cargo nextest
//! --partition count:K/N` splits tests (point `i` of the canonical order goes to shard `i mod N + 1`), so any
//! batch runner (GNU parallel, Slurm, a CI matrix) can run them; the merge of all N shards' JSON is the JSON
//! one machine gives for the whole sweep (rows keep their `index` in the whole sweep and are sorted by it;
//! a study whose unit of work holds several rows, as `ts-curve`'s source with its filters, numbers its rows
//! in the whole sweep's order, so the merge checks that every index is there once).
//!
//! Each document carries the sweep's `settings` (every flag that shapes its rows: the `--ts` list, the
//! policies, the configurations...), and the merge refuses shards whose settings differ, naming the first
//! differing one: N, the total and the rows' key alone let shards of `--ts 0.3e-3,0.2e-3` and `--ts
//! 0.3e-3,0.16e-3` merge into a sweep nobody ran. A shard past the sweep's points (`--shard 5/5` of a
//! one-point sweep) has no rows: it says so, and its JSON merges as any other.

use deltaloop_number::{cut, Bound, OutOfRange};
use serde_json::{json, Value};

/// Why `--shard K/N` is refused, or shard files do not merge ([`merge`]). `name` is a shard file's name,
/// `shown` the `--shard` value as given (cut to a bounded length).
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    /// A number outside its range (K, N, a row index).
    #[error(transparent)]
    Range(#[from] OutOfRange),
    /// `--shard` is not `K/N`.
    #[error("--shard '{shown}' is not of the form K/N (e.g. 2/4)")]
    NotKOverN {
        /// The value.
        shown: String,
    },
    /// K or N (`part`) is not a whole number (`text`, cut); the source says why.
    #[error("--shard '{shown}': {part} '{text}' is not a whole number")]
    NotWhole {
        /// The value.
        shown: String,
        /// `K` or `N`.
        part: &'static str,
        /// The part as given.
        text: String,
        /// Why.
        #[source]
        source: std::num::ParseIntError,
    },
    /// `study merge` with no file.
    #[error("merge: no shard files given")]
    NoFiles,
    /// A document without its `shard` object.
    #[error("{name}: no \"shard\" object (was it run with --shard K/N?)")]
    NoShard {
        /// The file.
        name: String,
    },
    /// A `shard` object without a whole `k`, `n` or `total` (`field`).
    #[error("{name}: shard.{field} missing or not a whole number")]
    ShardField {
        /// The file.
        name: String,
        /// The field.
        field: String,
    },
    /// Shards of sweeps of different sizes.
    #[error("{name}: shard of another sweep: N = {n}, total = {total}, the first file had N = {n0}, total = {t0}")]
    OtherSize {
        /// The file.
        name: String,
        /// Its N.
        n: usize,
        /// Its total.
        total: usize,
        /// The first file's N.
        n0: usize,
        /// The first file's total.
        t0: usize,
    },
    /// Shards whose settings differ: the first difference, with both values.
    #[error("{name}: shard of another sweep: its {at} is {mine}, {first}'s is {theirs}")]
    OtherSetting {
        /// The file.
        name: String,
        /// The setting's path (`settings.ts[1]`).
        at: String,
        /// Its value there.
        mine: String,
        /// The first file.
        first: String,
        /// The first file's value there.
        theirs: String,
    },
    /// One shard has settings and the other none (`mine`, `theirs` say which).
    #[error("{name}: shard of another sweep: it has {mine}, {first} has {theirs}")]
    OtherSettings {
        /// The file.
        name: String,
        /// What it has.
        mine: String,
        /// The first file.
        first: String,
        /// What the first file has.
        theirs: String,
    },
    /// A shard given twice.
    #[error("{name}: shard {k}/{n} given twice")]
    Twice {
        /// The file.
        name: String,
        /// K.
        k: usize,
        /// N.
        n: usize,
    },
    /// Not a JSON object.
    #[error("{name}: not a JSON object")]
    NotObject {
        /// The file.
        name: String,
    },
    /// No array of rows.
    #[error("{name}: no array of rows")]
    NoRows {
        /// The file.
        name: String,
    },
    /// Rows under another key than the first file's.
    #[error("{name}: rows under \"{key}\", the first file had \"{key0}\"")]
    OtherKey {
        /// The file.
        name: String,
        /// Its rows' key.
        key: String,
        /// The first file's.
        key0: String,
    },
    /// A row without its index.
    #[error("{name}: a row without \"index\"")]
    NoIndex {
        /// The file.
        name: String,
    },
    /// A shard of the sweep not given.
    #[error("merge: shard {k}/{n} is missing")]
    Missing {
        /// K.
        k: usize,
        /// N.
        n: usize,
    },
    /// A row index missing or given twice.
    #[error("merge: row index {want} is missing or given twice (found {found})")]
    RowIndex {
        /// The index expected.
        want: usize,
        /// The index found there.
        found: usize,
    },
    /// Not as many rows as the sweep's points.
    #[error("merge: {rows} rows for a sweep of {total} points")]
    RowCount {
        /// The rows.
        rows: usize,
        /// The sweep's points.
        total: usize,
    },
}

type Result<T> = std::result::Result<T, ShardError>;

/// The largest shard count accepted.
pub const MAX_SHARDS: usize = 10_000;

/// One shard: `k` of `n`, 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 1..=n.
    pub k: usize,
    /// Shards in all.
    pub n: usize,
}

impl Shard {
    /// Parses `K/N`.
    ///
    /// # Errors
    /// Not `K/N` with integers `1 <= K <= N <= MAX_SHARDS`; the message names `--shard`, the value and
    /// the bound.
    pub fn parse(text: &str) -> Result<Shard> {
        let shown = cut(text);
        let Some((k, n)) = text.split_once('/') else {
            return Err(ShardError::NotKOverN { shown });
        };
        let whole = |part: &'static str, text: &str| {
            text.trim()
                .parse::<usize>()
                .map_err(|source| ShardError::NotWhole {
                    shown: shown.clone(),
                    part,
                    text: cut(text),
                    source,
                })
        };
        let k = whole("K", k)?;
        let n = whole("N", n)?;
        let name = |part: &str| format!("--shard '{shown}': {part} = ");
        OutOfRange::test(
            name("N"),
            n,
            "",
            Bound::Within(1u32.into(), MAX_SHARDS.into()),
            "",
        )?;
        OutOfRange::test(
            name("K"),
            k,
            "",
            Bound::Within(1u32.into(), n.into()),
            format!(" (at most N = {n})"),
        )?;
        Ok(Shard { k, n })
    }

    /// Whether point `index` of the whole sweep belongs to this shard.
    pub fn has(&self, index: usize) -> bool {
        index % self.n == self.k - 1
    }

    /// The `(index, item)` pairs of this shard.
    pub fn select<T: Clone>(&self, items: &[T]) -> Vec<(usize, T)> {
        items
            .iter()
            .cloned()
            .enumerate()
            .filter(|(i, _)| self.has(*i))
            .collect()
    }

    /// For a shard with no points (`K` past the sweep's `points`: point `i` goes to shard `i mod N + 1`),
    /// the line that says so; `what` names the points (`points`, `sources`). None for a shard with points.
    pub fn empty_note(&self, points: usize, what: &str) -> Option<String> {
        (self.k > points).then(|| {
            format!(
                "shard {}/{} has no {what}: the sweep has {points} in all, so the shards past {points} \
                 are empty (its JSON, with no rows, merges with the other shards)",
                self.k, self.n
            )
        })
    }
}

/// The JSON of a study: the rows under `key`, the `settings` that define the sweep (every flag that
/// shapes its rows, as the command took them), and, for a shard, the shard's place.
pub fn shard_json(
    key: &str,
    rows: Value,
    settings: Value,
    shard: Option<Shard>,
    total: usize,
) -> Value {
    match shard {
        None => json!({ key: rows, "settings": settings }),
        Some(s) => json!({
            key: rows,
            "settings": settings,
            "shard": {"k": s.k, "n": s.n, "total": total},
        }),
    }
}

/// The first place where `a` and `b` differ, with the two values there: `(path, a's, b's)`, the path from
/// `path` as `settings.ts[1]` or `settings.from_bench[2].ts_s` (an object's keys in their order, an
/// array's items one by one when both have as many, else the whole arrays). None when they are equal.
fn first_difference(path: &str, a: &Value, b: &Value) -> Option<(String, String, String)> {
    let shown = |v: Option<&Value>| v.map_or("(none)".to_string(), |v| cut(&v.to_string()));
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let here = format!("{path}.{k}");
                match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => first_difference(&here, p, q),
                    (p, q) => Some((here, shown(p), shown(q))),
                }
            })
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (p, q))| first_difference(&format!("{path}[{i}]"), p, q)),
        _ => (a != b).then(|| (path.to_string(), shown(Some(a)), shown(Some(b)))),
    }
}

/// Merges shard documents (each `{KEY: [rows with "index"], "settings": {...}, "shard": {k, n, total}}`)
/// into the whole sweep's document `{KEY: [rows sorted by index], "settings": {...}}`, the one a single
/// run of the sweep gives. A shard with no rows (past the sweep's points) merges as any other.
///
/// # Errors
/// A document without shard information, shards of different sweeps (settings, N or total differ: the
/// first differing setting is named with both values), a shard given twice or missing, a row index out
/// of range, missing or given twice; each named.
pub fn merge(docs: &[(String, Value)]) -> Result<Value> {
    if docs.is_empty() {
        return Err(ShardError::NoFiles);
    }
    let mut key: Option<String> = None;
    let mut n_total: Option<(usize, usize)> = None;
    // the first file's settings (None: written before shards carried them), with its name
    let mut settings: Option<(&str, Option<&Value>)> = None;
    let mut seen_k = Vec::new();
    let mut rows: Vec<(usize, Value)> = Vec::new();
    for (name, doc) in docs {
        let shard = doc
            .get("shard")
            .ok_or_else(|| ShardError::NoShard { name: name.clone() })?;
        let get = |f: &str| -> Result<usize> {
            shard
                .get(f)
                .and_then(Value::as_u64)
                .map(|v| v as usize)
                .ok_or_else(|| ShardError::ShardField {
                    name: name.clone(),
                    field: f.to_string(),
                })
        };
        let (k, n, total) = (get("k")?, get("n")?, get("total")?);
        match n_total {
            None => n_total = Some((n, total)),
            Some((n0, t0)) if (n0, t0) != (n, total) => {
                return Err(ShardError::OtherSize {
                    name: name.clone(),
                    n,
                    total,
                    n0,
                    t0,
                })
            }
            _ => {}
        }
        let mine = doc.get("settings");
        match settings {
            None => settings = Some((name, mine)),
            Some((first, theirs)) => match (theirs, mine) {
                (Some(a), Some(b)) => {
                    if let Some((at, a, b)) = first_difference("settings", a, b) {
                        return Err(ShardError::OtherSetting {
                            name: name.clone(),
                            at,
                            mine: b,
                            first: first.to_string(),
                            theirs: a,
                        });
                    }
                }
                (None, None) => {}
                (a, b) => {
                    let has = |s: Option<&Value>| {
                        s.map_or(
                            "no settings (written by an older deltaloop?)".to_string(),
                            |s| format!("settings {}", cut(&s.to_string())),
                        )
                    };
                    return Err(ShardError::OtherSettings {
                        name: name.clone(),
                        mine: has(b),
                        first: first.to_string(),
                        theirs: has(a),
                    });
                }
            },
        }
        if seen_k.contains(&k) {
            return Err(ShardError::Twice {
                name: name.clone(),
                k,
                n,
            });
        }
        seen_k.push(k);
        let obj = doc
            .as_object()
            .ok_or_else(|| ShardError::NotObject { name: name.clone() })?;
        let k_name = obj
            .iter()
            .find(|(_, v)| v.is_array())
            .map(|(k, _)| k.clone())
            .ok_or_else(|| ShardError::NoRows { name: name.clone() })?;
        match &key {
            None => key = Some(k_name.clone()),
            Some(k0) if *k0 != k_name => {
                return Err(ShardError::OtherKey {
                    name: name.clone(),
                    key: k_name,
                    key0: k0.clone(),
                })
            }
            _ => {}
        }
        for r in obj[&k_name].as_array().into_iter().flatten() {
            let i = r
                .get("index")
                .and_then(Value::as_u64)
                .ok_or_else(|| ShardError::NoIndex { name: name.clone() })?
                as usize;
            OutOfRange::test(
                format!("{name}: row index "),
                i,
                "",
                Bound::Below(total.into()),
                " (the sweep's points)",
            )?;
            rows.push((i, r.clone()));
        }
    }
    let (n, total) = n_total.expect("at least one document");
    for k in 1..=n {
        if !seen_k.contains(&k) {
            return Err(ShardError::Missing { k, n });
        }
    }
    rows.sort_by_key(|(i, _)| *i);
    for (want, (i, _)) in rows.iter().enumerate() {
        if *i != want {
            return Err(ShardError::RowIndex { want, found: *i });
        }
    }
    if rows.len() != total {
        return Err(ShardError::RowCount {
            rows: rows.len(),
            total,
        });
    }
    let key = key.expect("at least one document");
    let rows: Vec<Value> = rows.into_iter().map(|(_, r)| r).collect();
    Ok(match settings.and_then(|(_, s)| s) {
        Some(s) => json!({ key: rows, "settings": s }),
        None => json!({ key: rows }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_points() {
        let items: Vec<u32> = (0..11).collect();
        let mut all: Vec<usize> = (1..=4)
            .flat_map(|k| Shard { k, n: 4 }.select(&items))
            .map(|(i, _)| i)
            .collect();
        all.sort_unstable();
        assert_eq!(all, (0..11).collect::<Vec<_>>());
    }

    #[test]
    fn bad_shards_are_refused_with_the_bound() {
        for (s, want) in [
            ("0/4", "K = 0"),
            ("5/4", "K = 5"),
            ("1/0", "N = 0"),
            ("a/4", "not a whole number"),
            ("3", "K/N"),
            ("1/100000", "10000"),
        ] {
            let e = Shard::parse(s).unwrap_err();
            assert!(format!("{e:#}").contains(want), "{s}: {e:#}");
            assert!(format!("{e:#}").contains("--shard"), "{s}: {e:#}");
        }
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { k: 2, n: 4 });
    }

    /// The merged document is the one machine's, digit for digit: every float read back exactly
    /// (serde_json's `float_roundtrip`; its default parser was off by an ulp on some, 12.728601317085733
    /// read as ...731).
    #[test]
    fn merge_keeps_every_float_to_the_bit() {
        let values: [f64; 5] = [
            12.728601317085733,
            0.1 + 0.2,
            1e-300,
            2.2250738585072014e-308,
            98.76543210987654,
        ];
        let rows: Vec<Value> = values
            .iter()
            .enumerate()
            .map(|(i, v)| json!({"index": i, "xr_max": v}))
            .collect();
        let text = shard_json(
            "results",
            Value::Array(rows),
            json!({}),
            Some(Shard { k: 1, n: 1 }),
            values.len(),
        )
        .to_string();
        let doc: Value = serde_json::from_str(&text).unwrap();
        let merged = merge(&[("a".into(), doc)]).unwrap();
        let back: Vec<f64> = merged["results"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["xr_max"].as_f64().unwrap())
            .collect();
        for (v, b) in values.iter().zip(&back) {
            assert_eq!(v.to_bits(), b.to_bits(), "{v:e} came back as {b:e}");
        }
    }

    /// The settings of one of `n` shards of a sweep over `ts`.
    fn shard_of(k: usize, n: usize, ts: &[f64], rows: Value, total: usize) -> (String, Value) {
        let settings = json!({"command": "study xr-max", "ts": ts, "policy": ["pipelined"]});
        let doc = shard_json("results", rows, settings, Some(Shard { k, n }), total);
        (format!("s{k}.json"), doc)
    }

    /// Shards with the same N, total and key but another `--ts` are of another sweep: refused, naming the
    /// first differing setting and both values.
    #[test]
    fn merge_refuses_shards_of_other_settings() {
        let a = shard_of(1, 2, &[3e-4, 2e-4], json!([{"index": 0}]), 2);
        let b = shard_of(2, 2, &[3e-4, 1.6e-4], json!([{"index": 1}]), 2);
        let e = merge(&[a.clone(), b]).unwrap_err().to_string();
        assert!(
            e.contains("s2.json: shard of another sweep: its settings.ts[1] is 0.00016, s1.json's is 0.0002"),
            "{e}"
        );
        let c = shard_of(2, 2, &[3e-4], json!([{"index": 1}]), 2);
        let e = merge(&[a.clone(), c]).unwrap_err().to_string();
        assert!(
            e.contains("its settings.ts is [0.0003], s1.json's is [0.0003,0.0002]"),
            "{e}"
        );
        // a shard without settings (an older deltaloop's) beside one with them
        let mut old = shard_of(2, 2, &[3e-4, 2e-4], json!([{"index": 1}]), 2);
        old.1.as_object_mut().unwrap().remove("settings");
        let e = merge(&[a.clone(), old.clone()]).unwrap_err().to_string();
        assert!(
            e.contains("s2.json: shard of another sweep: it has no settings (written by an older deltaloop?), s1.json has settings {"),
            "{e}"
        );
        // the same settings merge, and the whole sweep's document keeps them
        let b = shard_of(2, 2, &[3e-4, 2e-4], json!([{"index": 1}]), 2);
        let m = merge(&[b, a.clone()]).unwrap();
        assert_eq!(m["settings"], a.1["settings"]);
        assert_eq!(m["results"].as_array().unwrap().len(), 2);
        // shards that all predate settings still merge, as before
        let mut older = a;
        older.1.as_object_mut().unwrap().remove("settings");
        let m = merge(&[older, old]).unwrap();
        assert!(m.get("settings").is_none());
    }

    /// A shard past the sweep's points has no rows, says so, and merges with the others.
    #[test]
    fn an_empty_shard_says_so_and_merges() {
        let s = Shard { k: 5, n: 5 };
        assert!(s.select(&[0u8]).is_empty());
        let note = s.empty_note(1, "points").unwrap();
        assert!(
            note.contains("shard 5/5 has no points: the sweep has 1 in all"),
            "{note}"
        );
        assert!(Shard { k: 1, n: 5 }.empty_note(1, "points").is_none());
        let mut docs = vec![shard_of(1, 5, &[3e-4], json!([{"index": 0}]), 1)];
        docs.extend((2..=5).map(|k| shard_of(k, 5, &[3e-4], json!([]), 1)));
        let m = merge(&docs).unwrap();
        assert_eq!(m["results"], json!([{"index": 0}]));
    }

    #[test]
    fn merge_refuses_a_missing_shard() {
        let d = shard_json(
            "results",
            json!([{"index": 0}]),
            json!({}),
            Some(Shard { k: 1, n: 2 }),
            2,
        );
        let e = merge(&[("a".into(), d)]).unwrap_err();
        assert!(e.to_string().contains("shard 2/2 is missing"), "{e}");
    }
}
