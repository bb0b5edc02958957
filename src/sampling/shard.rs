//! `--shard K/N` and `deltaloop study merge`: a sweep splits into N shards the way `cargo nextest
//! --partition count:K/N` splits tests (point `i` of the canonical order goes to shard `i mod N + 1`), so any
//! batch runner (GNU parallel, Slurm, a CI matrix) can run them; the merge of all N shards' JSON is the JSON
//! one machine gives for the whole sweep (rows keep their `index` in the whole sweep and are sorted by it;
//! a study whose unit of work holds several rows, as `ts-curve`'s source with its filters, numbers its rows
//! in the whole sweep's order, so the merge checks that every index is there once).

use anyhow::{bail, Context, Result};
use deltaloop_nodes::number::cut;
use serde_json::{json, Value};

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
            bail!("--shard '{shown}' is not of the form K/N (e.g. 2/4)");
        };
        let k: usize = k
            .trim()
            .parse()
            .with_context(|| format!("--shard '{shown}': K '{}' is not a whole number", cut(k)))?;
        let n: usize = n
            .trim()
            .parse()
            .with_context(|| format!("--shard '{shown}': N '{}' is not a whole number", cut(n)))?;
        if !(1..=MAX_SHARDS).contains(&n) {
            bail!(
                "--shard '{shown}': N = {n} is out of range: it must be within [1, {MAX_SHARDS}]"
            );
        }
        if !(1..=n).contains(&k) {
            bail!("--shard '{shown}': K = {k} is out of range: it must be within [1, N = {n}]");
        }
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
}

/// The JSON of a shard: the rows under `key`, and the shard's place.
pub fn shard_json(key: &str, rows: Value, shard: Option<Shard>, total: usize) -> Value {
    match shard {
        None => json!({ key: rows }),
        Some(s) => json!({ key: rows, "shard": {"k": s.k, "n": s.n, "total": total} }),
    }
}

/// Merges shard documents (each `{KEY: [rows with "index"], "shard": {k, n, total}}`) into the whole
/// sweep's document `{KEY: [rows sorted by index]}`.
///
/// # Errors
/// A document without shard information, shards of different sweeps (N or total differ), a shard given
/// twice or missing, a row index out of range, missing or given twice; each named.
pub fn merge(docs: &[(String, Value)]) -> Result<Value> {
    if docs.is_empty() {
        bail!("merge: no shard files given");
    }
    let mut key: Option<String> = None;
    let mut n_total: Option<(usize, usize)> = None;
    let mut seen_k = Vec::new();
    let mut rows: Vec<(usize, Value)> = Vec::new();
    for (name, doc) in docs {
        let shard = doc.get("shard").with_context(|| {
            format!("{name}: no \"shard\" object (was it run with --shard K/N?)")
        })?;
        let get = |f: &str| -> Result<usize> {
            shard
                .get(f)
                .and_then(Value::as_u64)
                .map(|v| v as usize)
                .with_context(|| format!("{name}: shard.{f} missing or not a whole number"))
        };
        let (k, n, total) = (get("k")?, get("n")?, get("total")?);
        match n_total {
            None => n_total = Some((n, total)),
            Some((n0, t0)) if (n0, t0) != (n, total) => bail!(
                "{name}: shard of another sweep: N = {n}, total = {total}, the first file had N = {n0}, total = {t0}"
            ),
            _ => {}
        }
        if seen_k.contains(&k) {
            bail!("{name}: shard {k}/{n} given twice");
        }
        seen_k.push(k);
        let obj = doc
            .as_object()
            .with_context(|| format!("{name}: not a JSON object"))?;
        let k_name = obj
            .iter()
            .find(|(_, v)| v.is_array())
            .map(|(k, _)| k.clone())
            .with_context(|| format!("{name}: no array of rows"))?;
        match &key {
            None => key = Some(k_name.clone()),
            Some(k0) if *k0 != k_name => {
                bail!("{name}: rows under \"{k_name}\", the first file had \"{k0}\"")
            }
            _ => {}
        }
        for r in obj[&k_name].as_array().into_iter().flatten() {
            let i = r
                .get("index")
                .and_then(Value::as_u64)
                .with_context(|| format!("{name}: a row without \"index\""))?
                as usize;
            if i >= total {
                bail!("{name}: row index {i} is out of range: the sweep has {total} points");
            }
            rows.push((i, r.clone()));
        }
    }
    let (n, total) = n_total.expect("at least one document");
    for k in 1..=n {
        if !seen_k.contains(&k) {
            bail!("merge: shard {k}/{n} is missing");
        }
    }
    rows.sort_by_key(|(i, _)| *i);
    for (want, (i, _)) in rows.iter().enumerate() {
        if *i != want {
            bail!("merge: row index {want} is missing or given twice (found {i})");
        }
    }
    if rows.len() != total {
        bail!("merge: {} rows for a sweep of {total} points", rows.len());
    }
    let key = key.expect("at least one document");
    Ok(json!({ key: rows.into_iter().map(|(_, r)| r).collect::<Vec<_>>() }))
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

    #[test]
    fn merge_refuses_a_missing_shard() {
        let d = shard_json(
            "results",
            json!([{"index": 0}]),
            Some(Shard { k: 1, n: 2 }),
            2,
        );
        let e = merge(&[("a".into(), d)]).unwrap_err();
        assert!(e.to_string().contains("shard 2/2 is missing"), "{e}");
    }
}
