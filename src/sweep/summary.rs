//! `summary.csv`: one row per sweep point (the axis values without the replica), over the
//! point's successful runs: the means of PF, PF_rel and φ_s^p with their Student-t 95 %
//! half-widths over the replicas, and the jamming probability with its Wilson 95 % interval
//! ([`super::stats`]). A half-width needs two runs; an interval or mean without data is an
//! empty field, never NaN.

use super::results::{axis_value, parse_records, ResultRow, ResultsTable};
use super::spec::REPLICA_KEY;
use super::stats::{mean_ci95, wilson95};
use anyhow::{bail, Context};
use std::path::Path;

/// One row of summary.csv.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SummaryRow {
    /// Ordinal of the point, in run order.
    pub point: usize,
    /// The point's name (its runs' names without `_replica=r`).
    pub name: String,
    /// (axis key, value) without the replica.
    pub axes: Vec<(String, String)>,
    /// Successful runs.
    pub runs: usize,
    /// Runs that failed (error or unstable).
    pub failed: usize,
    pub pf_mean: Option<f64>,
    pub pf_ci95: Option<f64>,
    pub pf_rel_mean: Option<f64>,
    pub pf_rel_ci95: Option<f64>,
    pub phi_s_passed_mean: Option<f64>,
    pub phi_s_passed_ci95: Option<f64>,
    /// Jammed runs over the runs with moving discs (`jammed` not null).
    pub jam_probability: Option<f64>,
    pub jam_ci_low: Option<f64>,
    pub jam_ci_high: Option<f64>,
}

/// The summary.csv columns after the axis columns.
const COLUMNS: [&str; 11] = [
    "runs",
    "failed",
    "pf_mean",
    "pf_ci95",
    "pf_rel_mean",
    "pf_rel_ci95",
    "phi_s_passed_mean",
    "phi_s_passed_ci95",
    "jam_probability",
    "jam_ci_low",
    "jam_ci_high",
];

/// The point key of a row: its axes without the replica.
fn point_axes(r: &ResultRow) -> Vec<(String, String)> {
    r.axes
        .iter()
        .filter(|(k, _)| k != REPLICA_KEY)
        .cloned()
        .collect()
}

/// Groups `table`'s rows by point (in order of first appearance) and summarises each.
pub fn summarise(table: &ResultsTable) -> Vec<SummaryRow> {
    /// (point axes, its runs).
    type Group<'a> = (Vec<(String, String)>, Vec<&'a ResultRow>);
    let mut groups: Vec<Group> = Vec::new();
    for r in &table.rows {
        let key = point_axes(r);
        match groups.iter_mut().find(|g| g.0 == key) {
            Some(g) => g.1.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    let replicated = table.axis_keys.iter().any(|k| k == REPLICA_KEY);
    groups
        .into_iter()
        .enumerate()
        .map(|(point, (axes, rows))| {
            let ok: Vec<&crate::passing::PassingResult> = rows
                .iter()
                .filter(|r| r.ok())
                .filter_map(|r| r.passing.as_ref())
                .collect();
            let split = |v: Vec<f64>| match mean_ci95(&v) {
                Some((m, h)) => (Some(m), h),
                None => (None, None),
            };
            let (pf_mean, pf_ci95) = split(ok.iter().map(|p| p.pf).collect());
            let (pf_rel_mean, pf_rel_ci95) = split(ok.iter().filter_map(|p| p.pf_rel).collect());
            let (phi_mean, phi_ci95) = split(ok.iter().map(|p| p.phi_s_passed).collect());
            let jams: Vec<bool> = ok.iter().filter_map(|p| p.jammed).collect();
            let wilson = wilson95(jams.iter().filter(|&&j| j).count(), jams.len());
            let first = rows[0];
            let name = if replicated {
                first
                    .name
                    .rsplit_once(&format!("_{REPLICA_KEY}="))
                    .map_or(first.name.clone(), |(a, _)| a.to_string())
            } else {
                first.name.clone()
            };
            SummaryRow {
                point,
                name,
                axes,
                runs: ok.len(),
                failed: rows.len() - ok.len(),
                pf_mean,
                pf_ci95,
                pf_rel_mean,
                pf_rel_ci95,
                phi_s_passed_mean: phi_mean,
                phi_s_passed_ci95: phi_ci95,
                jam_probability: wilson.map(|w| w.0),
                jam_ci_low: wilson.map(|w| w.1),
                jam_ci_high: wilson.map(|w| w.2),
            }
        })
        .collect()
}

fn field(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or(String::new(), |x| x.to_string())
}

/// summary.csv text: `point,name,<axis keys without the replica>,runs,failed,pf_mean,...`.
pub fn to_csv(axis_keys: &[String], rows: &[SummaryRow]) -> String {
    let keys: Vec<&String> = axis_keys.iter().filter(|k| *k != REPLICA_KEY).collect();
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let header: Vec<String> = ["point".to_string(), "name".to_string()]
        .into_iter()
        .chain(keys.iter().map(|k| k.to_string()))
        .chain(COLUMNS.iter().map(|s| s.to_string()))
        .collect();
    w.write_record(&header).expect("in-memory CSV");
    for r in rows {
        let mut f = vec![r.point.to_string(), r.name.clone()];
        for k in &keys {
            f.push(axis_value(&r.axes, k).unwrap_or("").to_string());
        }
        f.push(r.runs.to_string());
        f.push(r.failed.to_string());
        for v in [
            r.pf_mean,
            r.pf_ci95,
            r.pf_rel_mean,
            r.pf_rel_ci95,
            r.phi_s_passed_mean,
            r.phi_s_passed_ci95,
            r.jam_probability,
            r.jam_ci_low,
            r.jam_ci_high,
        ] {
            f.push(field(v));
        }
        w.write_record(&f).expect("in-memory CSV");
    }
    String::from_utf8(w.into_inner().expect("in-memory CSV")).expect("UTF-8 fields")
}

/// Parses summary.csv text as written by [`to_csv`]: (axis keys, rows).
pub fn parse_csv(text: &str) -> anyhow::Result<(Vec<String>, Vec<SummaryRow>)> {
    let records = parse_records(text)?;
    let Some((header, body)) = records.split_first() else {
        bail!("the file is empty (expected a header point,name,...)");
    };
    let runs = header
        .iter()
        .position(|h| h == "runs")
        .context("missing column `runs`")?;
    if header.len() != runs + 11 || header[0] != "point" || header[1] != "name" {
        bail!("expected the columns point,name,<axes>,runs,failed,pf_mean,…,jam_ci_high");
    }
    let keys: Vec<String> = header[2..runs].to_vec();
    let mut rows = Vec::with_capacity(body.len());
    for (row_no, rec) in super::results::numbered_records(header, body)? {
        let opt = |c: usize| -> anyhow::Result<Option<f64>> {
            let v = &rec[runs + c];
            if v.is_empty() {
                return Ok(None);
            }
            v.parse()
                .map(Some)
                .with_context(|| format!("record {row_no}: `{v}` in `{}`", COLUMNS[c]))
        };
        let int = |v: &str, what: &str| -> anyhow::Result<usize> {
            v.parse()
                .with_context(|| format!("record {row_no}: bad `{what}` `{v}`"))
        };
        rows.push(SummaryRow {
            point: int(&rec[0], "point")?,
            name: rec[1].clone(),
            axes: keys
                .iter()
                .cloned()
                .zip(rec[2..runs].iter().cloned())
                .collect(),
            runs: int(&rec[runs], "runs")?,
            failed: int(&rec[runs + 1], "failed")?,
            pf_mean: opt(2)?,
            pf_ci95: opt(3)?,
            pf_rel_mean: opt(4)?,
            pf_rel_ci95: opt(5)?,
            phi_s_passed_mean: opt(6)?,
            phi_s_passed_ci95: opt(7)?,
            jam_probability: opt(8)?,
            jam_ci_low: opt(9)?,
            jam_ci_high: opt(10)?,
        });
    }
    Ok((keys, rows))
}

/// Writes `dir/summary.csv` of `table` atomically.
pub fn write(table: &ResultsTable, dir: &Path) -> anyhow::Result<()> {
    let text = to_csv(&table.axis_keys, &summarise(table));
    crate::output::atomic::write_atomic(&dir.join("summary.csv"), text.as_bytes())?;
    Ok(())
}
