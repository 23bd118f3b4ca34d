//! `checkpoint.bin`: everything a run needs to continue bit for bit, written atomically into
//! `--out` every `run.checkpoint_every` steps and when the run is interrupted, read back by
//! `rockflow run --resume` (and by a sweep that finds an unfinished case).
//!
//! Layout: the magic `RFLOWCKP`, the format version (u32, little-endian), the 64-bit FNV-1a
//! checksum of the body (u64, little-endian: a flipped bit anywhere in it is refused as
//! damaged), then the body, two postcard records: the [`Header`] (hash of the effective case, step, backend, precision) and the
//! [`RunState`] (populations, the DEM with its contact springs, the flux and throat
//! accumulators, the byte length of `particles.csv.partial` at the step, the run's counters).
//! postcard stores floats as their IEEE bits, so the state comes back exactly.
//!
//! What a checkpoint does not keep, because the case rebuilds it identically: the geometry,
//! the covered cells (rasterised again from the discs), the throats and probes, the output
//! schedule. Not kept either: the per-part timings and the GPU traffic counters of
//! `summary.json`, which restart from zero (they describe the process, not the physics).

use crate::case::Case;
use crate::coupling::SolverState;
use crate::output::atomic::write_atomic;
use crate::output::OutputError;
use crate::probes::channels::ChannelMeterState;
use crate::probes::flux::FluxMeterState;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file name in `--out`.
pub const FILE: &str = "checkpoint.bin";
/// The first 8 bytes of every checkpoint.
pub const MAGIC: [u8; 8] = *b"RFLOWCKP";
/// Bumped whenever the layout of [`Header`] or [`RunState`] changes.
pub const FORMAT_VERSION: u32 = 2;

/// What is checked before the state is read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`case_hash`] of the case that wrote it.
    pub case_hash: String,
    /// Steps done.
    pub step: u64,
    /// "cpu" or "gpu".
    pub backend: String,
    /// "f32" or "f64".
    pub precision: String,
}

/// Everything a run carries from step to step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Populations and DEM (discs, contact springs); also the guard's last good state.
    pub solver: SolverState,
    /// The section meter's accumulators (`[flux]`).
    pub flux: Option<FluxMeterState>,
    /// The throat meter's accumulators (`flux.channels`).
    pub channels: Option<ChannelMeterState>,
    /// Bytes of `particles.csv.partial` that belong to steps up to this one: a resumed run
    /// cuts the file there and appends, so no row is lost or written twice.
    pub particles_csv_bytes: u64,
    /// Σ f at step 0 (the summary's mass drift is against it).
    pub mass0: f64,
    /// Seconds of stepping and of the whole run so far (the summary adds the resumed part).
    pub step_seconds: f64,
    pub wall_seconds: f64,
}

/// A checkpoint read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub header: Header,
    pub state: RunState,
}

/// Why a checkpoint cannot be resumed (bad input: exit 2).
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: no checkpoint to resume from; run without --resume (set [run] checkpoint_every = N to write checkpoints)")]
    Missing { path: PathBuf },
    #[error("{path}: not a rockflow checkpoint ({reason})")]
    NotACheckpoint { path: PathBuf, reason: String },
    #[error("{path}: checkpoint format version {found}, this rockflow reads version {expected}; run the case again without --resume")]
    Version {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{path}: the checkpoint is of precision {found}, the case runs in {expected} (run.precision)")]
    Precision {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path}: the checkpoint was written by the {found} backend, this run uses {expected} (run.backend or --backend)")]
    Backend {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path}: the checkpoint is of another case (case hash {found}, this case {expected}); only the same case with the same --set overrides resumes (run.checkpoint_every, run.keep_checkpoints and the backend choice may differ)")]
    OtherCase {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path}: --resume found no checkpoint, and the folder holds the outputs of another case (summary.json of case hash {found}, this case {expected}); choose another --out, or run without --resume to replace them")]
    OtherOutputs {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path}: the checkpoint is at step {step}, past the run's {total} steps")]
    PastEnd {
        path: PathBuf,
        step: u64,
        total: u64,
    },
}

/// 64-bit FNV-1a (stable across platforms and Rust versions) of the case as JSON, with the
/// keys that do not change the physics or the outputs (`run.checkpoint_every`,
/// `run.keep_checkpoints`, `run.backend`) at their defaults. Floats are written in shortest
/// round-trip form, so two cases hash alike exactly when they are equal.
pub fn case_hash(case: &Case) -> String {
    let mut c = case.clone();
    let d = crate::case::Run::default();
    c.run.checkpoint_every = d.checkpoint_every;
    c.run.keep_checkpoints = d.keep_checkpoints;
    c.run.backend = d.backend;
    let text = serde_json::to_string(&c).expect("a case serialises to JSON");
    format!("{:016x}", fnv1a(text.as_bytes()))
}

/// 64-bit FNV-1a of `bytes` (Fowler, Noll & Vo: offset basis 0xcbf29ce484222325, prime
/// 0x100000001b3); every single-bit change alters it.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// "f32" or "f64" of a case.
pub fn precision_name(case: &Case) -> String {
    format!("{:?}", case.run.precision).to_lowercase()
}

/// The checkpoint's path in `out_dir`.
pub fn path(out_dir: &Path) -> PathBuf {
    out_dir.join(FILE)
}

/// The file's bytes.
pub fn encode(header: &Header, state: &RunState) -> Vec<u8> {
    // postcard only fails on a writer that runs out of room; a Vec never does.
    let mut body = postcard::to_stdvec(header).expect("header serialises");
    body.extend(postcard::to_stdvec(state).expect("state serialises"));
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&fnv1a(&body).to_le_bytes());
    bytes.extend(body);
    bytes
}

/// Writes `checkpoint.bin` atomically (a temporary file renamed over the old one: a kill at
/// any moment leaves the previous checkpoint or the new one, never half of one).
pub fn write(out_dir: &Path, header: &Header, state: &RunState) -> Result<(), OutputError> {
    write_atomic(&path(out_dir), &encode(header, state))
}

/// Reads the checkpoint in `out_dir` and checks, in this order, that it is one, its format
/// version, its precision, its backend and its case against the run about to start.
pub fn read(
    out_dir: &Path,
    case: &Case,
    backend: &str,
    total_steps: u64,
) -> anyhow::Result<Checkpoint> {
    let path = path(out_dir);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CheckpointError::Missing { path }.into())
        }
        Err(e) => return Err(OutputError::io(&path, e).into()),
    };
    decode(&path, &bytes, case, backend, total_steps)
}

/// Where `--resume` continues: the checkpoint in `out_dir` ([`read`], which refuses one that
/// does not fit), or None when there is none yet, so the run starts from step 0 with a note,
/// as molecular-dynamics codes do when a batch job is requeued after being killed before its
/// first checkpoint. Without a checkpoint it refuses only a folder whose `summary.json` was
/// written by another case (or by a rockflow that did not record the case); the partial
/// outputs of a killed run name no case and are replaced, as a fresh run replaces them.
pub fn resume_point(
    out_dir: &Path,
    case: &Case,
    backend: &str,
    total_steps: u64,
) -> anyhow::Result<Option<Checkpoint>> {
    match read(out_dir, case, backend, total_steps) {
        Err(e) if matches!(e.downcast_ref(), Some(CheckpointError::Missing { .. })) => {
            fresh_start(out_dir, case)?;
            Ok(None)
        }
        other => other.map(Some),
    }
}

/// `--resume` without a checkpoint in `out_dir` ([`resume_point`]): refuses a folder whose
/// `summary.json` is another case's, else notes that the run starts from step 0.
pub fn fresh_start(out_dir: &Path, case: &Case) -> anyhow::Result<()> {
    let summary = out_dir.join("summary.json");
    if let Some(found) = summary_case_hash(&summary) {
        let expected = case_hash(case);
        if found != expected {
            return Err(CheckpointError::OtherOutputs {
                path: summary,
                found,
                expected,
            }
            .into());
        }
    }
    crate::errln!(
        "note: --resume: no {FILE} in {} yet, starting from step 0",
        out_dir.display()
    );
    Ok(())
}

/// The `case_hash` a `summary.json` records: None without the file, "none" for one that
/// records no case (or cannot be read as a summary).
fn summary_case_hash(summary: &Path) -> Option<String> {
    let text = std::fs::read_to_string(summary).ok()?;
    let value: Option<serde_json::Value> = serde_json::from_str(&text).ok();
    Some(
        value
            .as_ref()
            .and_then(|v| v.get("case_hash"))
            .and_then(|h| h.as_str())
            .unwrap_or("none")
            .to_string(),
    )
}

/// [`read`] of bytes already loaded (`path` names them in messages).
pub fn decode(
    path: &Path,
    bytes: &[u8],
    case: &Case,
    backend: &str,
    total_steps: u64,
) -> anyhow::Result<Checkpoint> {
    let not = |reason: &str| CheckpointError::NotACheckpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    };
    if bytes.len() < 12 || bytes[..8] != MAGIC {
        return Err(not("it does not start with RFLOWCKP").into());
    }
    let found = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if found != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            path: path.to_path_buf(),
            found,
            expected: FORMAT_VERSION,
        }
        .into());
    }
    if bytes.len() < 20 {
        return Err(not("truncated before its checksum").into());
    }
    let stored = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let body = &bytes[20..];
    if fnv1a(body) != stored {
        return Err(not("truncated or damaged: the checksum of its body does not match").into());
    }
    let (header, rest): (Header, &[u8]) =
        postcard::take_from_bytes(body).map_err(|e| not(&format!("unreadable header: {e}")))?;
    let expected = precision_name(case);
    if header.precision != expected {
        return Err(CheckpointError::Precision {
            path: path.to_path_buf(),
            found: header.precision,
            expected,
        }
        .into());
    }
    if header.backend != backend {
        return Err(CheckpointError::Backend {
            path: path.to_path_buf(),
            found: header.backend,
            expected: backend.into(),
        }
        .into());
    }
    let expected = case_hash(case);
    if header.case_hash != expected {
        return Err(CheckpointError::OtherCase {
            path: path.to_path_buf(),
            found: header.case_hash,
            expected,
        }
        .into());
    }
    if header.step > total_steps {
        return Err(CheckpointError::PastEnd {
            path: path.to_path_buf(),
            step: header.step,
            total: total_steps,
        }
        .into());
    }
    let state: RunState =
        postcard::from_bytes(rest).map_err(|e| not(&format!("truncated or damaged state: {e}")))?;
    Ok(Checkpoint { header, state })
}

/// Removes the checkpoint of a finished run (a missing one is fine).
pub fn remove(out_dir: &Path) -> Result<(), OutputError> {
    let p = path(out_dir);
    match std::fs::remove_file(&p) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(OutputError::io(&p, e)),
    }
}

/// Whether `out_dir` holds a checkpoint file (not checked).
pub fn exists(out_dir: &Path) -> bool {
    path(out_dir).is_file()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coupling::State;

    fn sample(case: &Case) -> (Header, RunState) {
        (
            Header {
                case_hash: case_hash(case),
                step: 7,
                backend: "cpu".into(),
                precision: precision_name(case),
            },
            RunState {
                solver: SolverState {
                    // Values whose bits must survive: a subnormal, −0 and 1 ulp above 1.
                    populations: State::F32(vec![1e-40, -0.0, f32::from_bits(0x3f80_0001)]),
                    dem: None,
                },
                flux: None,
                channels: None,
                particles_csv_bytes: 123,
                mass0: 0.1 + 0.2,
                step_seconds: 1.5,
                wall_seconds: 2.5,
            },
        )
    }

    #[test]
    fn round_trip_is_bit_exact_and_each_mismatch_is_named() {
        let case = Case::default();
        let (h, s) = sample(&case);
        let bytes = encode(&h, &s);
        let p = Path::new("out/checkpoint.bin");
        let back = decode(p, &bytes, &case, "cpu", 10).unwrap();
        assert_eq!(back.header, h);
        let (State::F32(a), State::F32(b)) =
            (&back.state.solver.populations, &s.solver.populations)
        else {
            panic!("precision changed")
        };
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert_eq!(back.state, s);

        let msg = |r: anyhow::Result<Checkpoint>| format!("{:#}", r.unwrap_err());
        let mut f64case = case.clone();
        f64case.run.precision = crate::case::Precision::F64;
        assert!(msg(decode(p, &bytes, &f64case, "cpu", 10)).contains("precision f32"));
        assert!(msg(decode(p, &bytes, &case, "gpu", 10)).contains("cpu backend"));
        let mut other = case.clone();
        other.fluid.density *= 2.0;
        assert!(msg(decode(p, &bytes, &other, "cpu", 10)).contains("another case"));
        assert!(msg(decode(p, &bytes, &case, "cpu", 5)).contains("past the run's 5 steps"));
        let mut v9 = bytes.clone();
        v9[8] = 9;
        assert!(msg(decode(p, &v9, &case, "cpu", 10)).contains("format version 9"));
        assert!(msg(decode(p, b"PK\x03\x04zip", &case, "cpu", 10)).contains("not a rockflow"));
        assert!(msg(decode(p, &bytes[..bytes.len() - 3], &case, "cpu", 10)).contains("damaged"));
        // Every bit of the body is covered by the checksum, the first and the last alike.
        for at in [20, bytes.len() - 1] {
            let mut flipped = bytes.clone();
            flipped[at] ^= 1;
            assert!(msg(decode(p, &flipped, &case, "cpu", 10)).contains("damaged"));
        }
        // The keys that change neither physics nor outputs leave the hash alone.
        let mut same = case.clone();
        same.run.checkpoint_every = 50;
        same.run.keep_checkpoints = true;
        same.run.backend = crate::case::BackendChoice::Gpu;
        assert_eq!(case_hash(&same), case_hash(&case));
    }
}
