//! What a sweep leaves on disk: `sweep-plan.json` (its cases), `result.json` of each finished
//! run, `error.json` of a failed one, and `results.csv` (one row per case), with a reader for
//! the CSV (for `--merge` and the plots).

use crate::passing::{FluxStats, PassingResult};
use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// File name of a finished run's result.
pub const RESULT_FILE: &str = "result.json";
/// File name of a failed run's record (the run is retried by the next sweep).
pub const ERROR_FILE: &str = "error.json";

/// File name of the sweep's list of cases, in its output folder.
pub const PLAN_FILE: &str = "sweep-plan.json";

/// `sweep-plan.json`: the name of every case of the sweep, by index (all of them, also in a
/// shard's run), so that `--merge` knows the sweep's size and names the cases it lacks.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PlanRecord {
    pub cases: Vec<String>,
}

/// `references/<id>/result.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ReferenceResult {
    pub id: String,
    /// Hash of the reference's canonical case TOML (`case.toml`).
    pub case_hash: String,
    pub flux: FluxStats,
    pub seconds: f64,
}

/// `cases/<name>/result.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CaseResult {
    pub index: usize,
    pub name: String,
    /// Hash of the case's canonical TOML (`case.toml`).
    pub case_hash: String,
    /// Id of the reference run (folder under `references/`).
    pub reference: String,
    /// Id of the hydraulic reference run (folder under `hydraulic/`).
    #[serde(default)]
    pub hydraulic: String,
    /// Id of the open-channel reference run (folder under `open/`); empty in a result written
    /// before it existed, whose passing factors the next sweep recomputes.
    #[serde(default)]
    pub open: String,
    /// (axis key, value), in axis order.
    pub axes: Vec<(String, String)>,
    pub flux: FluxStats,
    pub passing: PassingResult,
    pub seconds: f64,
}

/// `error.json` of a failed run (case or reference).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FailedRun {
    pub index: Option<usize>,
    pub name: String,
    pub axes: Vec<(String, String)>,
    pub reference: String,
    #[serde(default)]
    pub hydraulic: String,
    #[serde(default)]
    pub open: String,
    /// "error" or "unstable".
    pub status: String,
    pub message: String,
    pub seconds: f64,
}

/// Reads and parses a JSON file; `None` when it is missing or does not parse.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// One row of results.csv.
#[derive(Clone, Debug, PartialEq)]
pub struct ResultRow {
    pub index: usize,
    pub name: String,
    /// (axis key, value), in axis order.
    pub axes: Vec<(String, String)>,
    /// `None` for a failed case.
    pub passing: Option<PassingResult>,
    /// "ok", "error" or "unstable".
    pub status: String,
    pub seconds: f64,
    pub reference: String,
    /// Id of the hydraulic reference (empty when unknown).
    pub hydraulic: String,
    pub message: String,
}

impl ResultRow {
    pub fn ok(&self) -> bool {
        self.status == "ok" && self.passing.is_some()
    }

    /// The value of an axis column as a number (`None` when absent or not numeric). `key` is
    /// matched as written and, for a bare key, also as `scene.<key>` (and the reverse).
    pub fn axis_f64(&self, key: &str) -> Option<f64> {
        axis_value(&self.axes, key)?.parse().ok()
    }
}

/// The value of the axis `key` (or its `scene.` twin) in `axes`.
pub fn axis_value<'a>(axes: &'a [(String, String)], key: &str) -> Option<&'a str> {
    let twin = match key.strip_prefix("scene.") {
        Some(bare) => bare.to_string(),
        None => format!("scene.{key}"),
    };
    axes.iter()
        .find(|(k, _)| k == key || *k == twin)
        .map(|(_, v)| v.as_str())
}

impl From<&CaseResult> for ResultRow {
    fn from(r: &CaseResult) -> Self {
        ResultRow {
            index: r.index,
            name: r.name.clone(),
            axes: r.axes.clone(),
            passing: Some(r.passing.clone()),
            status: "ok".into(),
            seconds: r.seconds,
            reference: r.reference.clone(),
            hydraulic: r.hydraulic.clone(),
            message: String::new(),
        }
    }
}

impl From<&FailedRun> for ResultRow {
    fn from(r: &FailedRun) -> Self {
        ResultRow {
            index: r.index.unwrap_or(usize::MAX),
            name: r.name.clone(),
            axes: r.axes.clone(),
            passing: None,
            status: r.status.clone(),
            seconds: r.seconds,
            reference: r.reference.clone(),
            hydraulic: r.hydraulic.clone(),
            message: r.message.clone(),
        }
    }
}

/// Result columns after the axis columns.
const RESULT_COLUMNS: [&str; 21] = [
    "pf",
    "pf_s",
    "pf_f",
    "phi_s_passed",
    "q_s",
    "q_f",
    "q_s0",
    "q_f0",
    "pf_window_std",
    "pf_s_window_std",
    "pf_f_window_std",
    "windows",
    "jammed",
    "phi_s_reached",
    "pf_hyd",
    "pf_rel",
    "status",
    "seconds",
    "reference",
    "hydraulic",
    "message",
];

/// An optional number as a CSV field (empty for none).
fn opt_field<T: ToString>(v: &Option<T>) -> String {
    v.as_ref().map_or(String::new(), T::to_string)
}

/// results.csv text: `index,name,<axis keys>,pf,...,status,seconds,reference,message`, rows in
/// the given order. Numbers are written in Rust's shortest round-trip form; a failed case has
/// empty result fields.
pub fn to_csv(axis_keys: &[String], rows: &[ResultRow]) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let header: Vec<String> = ["index".to_string(), "name".to_string()]
        .into_iter()
        .chain(axis_keys.iter().cloned())
        .chain(RESULT_COLUMNS.iter().map(|s| s.to_string()))
        .collect();
    let write = |w: &mut csv::Writer<Vec<u8>>, f: &[String]| {
        w.write_record(f)
            .expect("writing CSV to memory cannot fail")
    };
    write(&mut w, &header);
    for r in rows {
        let mut f: Vec<String> = vec![r.index.to_string(), r.name.clone()];
        for k in axis_keys {
            f.push(axis_value(&r.axes, k).unwrap_or("").to_string());
        }
        match &r.passing {
            Some(p) => f.extend([
                p.pf.to_string(),
                p.pf_s.to_string(),
                p.pf_f.to_string(),
                p.phi_s_passed.to_string(),
                p.q_s.to_string(),
                p.q_f.to_string(),
                p.q_s0.to_string(),
                p.q_f0.to_string(),
                p.pf_window_std.to_string(),
                p.pf_s_window_std.to_string(),
                p.pf_f_window_std.to_string(),
                p.windows.to_string(),
                opt_field(&p.jammed),
                p.phi_s_reached.to_string(),
                opt_field(&p.pf_hyd),
                opt_field(&p.pf_rel),
            ]),
            None => f.extend(std::iter::repeat_n(String::new(), 16)),
        }
        f.extend([
            r.status.clone(),
            format!("{:.3}", r.seconds),
            r.reference.clone(),
            r.hydraulic.clone(),
            r.message.clone(),
        ]);
        write(&mut w, &f);
    }
    let bytes = w.into_inner().expect("in-memory CSV");
    String::from_utf8(bytes).expect("the fields are UTF-8")
}

/// Splits CSV text into records (RFC 4180, by the `csv` crate: quoted fields may hold commas,
/// doubled quotes and line breaks). Blank lines are skipped.
pub fn parse_records(text: &str) -> anyhow::Result<Vec<Vec<String>>> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut records = Vec::new();
    for (k, rec) in r.records().enumerate() {
        let rec = rec.with_context(|| format!("record {}", k + 1))?;
        if rec.len() == 1 && rec[0].is_empty() {
            continue;
        }
        records.push(rec.iter().map(str::to_string).collect());
    }
    Ok(records)
}

/// The records of a CSV body with their line numbers (the header is line 1), each checked to
/// have as many fields as the header.
pub(crate) fn numbered_records<'a>(
    header: &[String],
    body: &'a [Vec<String>],
) -> anyhow::Result<Vec<(usize, &'a Vec<String>)>> {
    body.iter()
        .enumerate()
        .map(|(k, rec)| {
            let row_no = k + 2;
            if rec.len() != header.len() {
                bail!(
                    "record {row_no}: {} fields, but the header has {}",
                    rec.len(),
                    header.len()
                );
            }
            Ok((row_no, rec))
        })
        .collect()
}

/// Parsed results.csv: the axis keys (the columns between `name` and `pf`) and the rows.
#[derive(Clone, Debug, PartialEq)]
pub struct ResultsTable {
    pub axis_keys: Vec<String>,
    pub rows: Vec<ResultRow>,
}

/// Parses results.csv text as written by [`to_csv`].
pub fn parse_csv(text: &str) -> anyhow::Result<ResultsTable> {
    let records = parse_records(text)?;
    let Some((header, body)) = records.split_first() else {
        bail!("the file is empty (expected a header index,name,...)");
    };
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("missing column `{name}`"))
    };
    let (ci, cn, cpf) = (col("index")?, col("name")?, col("pf")?);
    if ci != 0 || cn != 1 || cpf < 2 {
        bail!("expected the columns index,name,<axes>,pf,... in that order");
    }
    let axis_keys: Vec<String> = header[2..cpf].to_vec();
    let cols: Vec<usize> = RESULT_COLUMNS
        .iter()
        .map(|c| col(c))
        .collect::<anyhow::Result<_>>()?;
    let mut rows = Vec::with_capacity(body.len());
    for (row_no, rec) in numbered_records(header, body)? {
        let r = Record {
            fields: rec,
            cols: &cols,
            row_no,
        };
        rows.push(ResultRow {
            index: rec[0]
                .parse()
                .with_context(|| format!("record {row_no}: bad index `{}`", rec[0]))?,
            name: rec[1].clone(),
            axes: axis_keys
                .iter()
                .cloned()
                .zip(rec[2..cpf].iter().cloned())
                .collect(),
            passing: r.passing()?,
            status: r.get(16).to_string(),
            seconds: if r.get(17).is_empty() {
                0.0
            } else {
                r.num(17)?
            },
            reference: r.get(18).to_string(),
            hydraulic: r.get(19).to_string(),
            message: r.get(20).to_string(),
        });
    }
    Ok(ResultsTable { axis_keys, rows })
}

/// One record of results.csv, read by [`RESULT_COLUMNS`] index.
struct Record<'a> {
    fields: &'a [String],
    /// The field index of each of [`RESULT_COLUMNS`].
    cols: &'a [usize],
    /// The record's line, for messages.
    row_no: usize,
}

impl Record<'_> {
    fn get(&self, c: usize) -> &str {
        self.fields[self.cols[c]].as_str()
    }

    fn num(&self, c: usize) -> anyhow::Result<f64> {
        self.get(c).parse::<f64>().with_context(|| {
            format!(
                "record {}: `{}` is not a number (column `{}`)",
                self.row_no,
                self.get(c),
                RESULT_COLUMNS[c]
            )
        })
    }

    fn opt_num(&self, c: usize) -> anyhow::Result<Option<f64>> {
        if self.get(c).is_empty() {
            Ok(None)
        } else {
            self.num(c).map(Some)
        }
    }

    /// The passing factors (none for a failed case: an empty `pf`).
    fn passing(&self) -> anyhow::Result<Option<PassingResult>> {
        if self.get(0).is_empty() {
            return Ok(None);
        }
        let row_no = self.row_no;
        Ok(Some(PassingResult {
            pf: self.num(0)?,
            pf_s: self.num(1)?,
            pf_f: self.num(2)?,
            phi_s_passed: self.num(3)?,
            q_s: self.num(4)?,
            q_f: self.num(5)?,
            q_s0: self.num(6)?,
            q_f0: self.num(7)?,
            pf_window_std: self.num(8)?,
            pf_s_window_std: self.num(9)?,
            pf_f_window_std: self.num(10)?,
            windows: self
                .get(11)
                .parse()
                .with_context(|| format!("record {row_no}: bad `windows`"))?,
            jammed: match self.get(12) {
                "" => None,
                v => Some(
                    v.parse()
                        .with_context(|| format!("record {row_no}: bad `jammed`"))?,
                ),
            },
            phi_s_reached: self.num(13)?,
            pf_hyd: self.opt_num(14)?,
            pf_rel: self.opt_num(15)?,
            // Not columns of results.csv: each case's summary.json and passages.csv hold them.
            passages: 0,
            clogs: Vec::new(),
        }))
    }
}

/// Reads and parses a results CSV, naming the file in errors.
pub fn read_csv(path: &Path) -> anyhow::Result<ResultsTable> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_csv(&text).with_context(|| format!("bad results file {}", path.display()))
}

/// Writes results.csv atomically.
pub fn write_csv(path: &Path, axis_keys: &[String], rows: &[ResultRow]) -> anyhow::Result<()> {
    crate::output::atomic::write_atomic(path, to_csv(axis_keys, rows).as_bytes())?;
    Ok(())
}

/// The results file of a shard (`results-shard-I-of-N.csv`) or of a whole sweep.
pub fn csv_path(out: &Path, shard: Option<crate::sweep::Shard>) -> PathBuf {
    match shard {
        Some(s) => out.join(format!("results-shard-{}-of-{}.csv", s.index, s.count)),
        None => out.join("results.csv"),
    }
}
