//! The sweep file and its expansion into a plan: the cases (Cartesian product of the axes, in
//! file order, last axis fastest) and the reference runs they share.

use crate::case::{Case, CaseError};
use crate::passing::{hydraulic_case, reference_case};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A sweep file that cannot be used. Every variant names the sweep file; all of them are bad
/// input (exit code 2) and are reported before anything runs.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{file}: cannot read")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    /// The base case (with `set`) is not a valid case.
    #[error("{file}: base case")]
    Base {
        file: PathBuf,
        #[source]
        source: Box<CaseError>,
    },
    /// One axis value does not apply to the base case.
    #[error("{file}: axes.{key} = {value}")]
    Axis {
        file: PathBuf,
        key: String,
        value: String,
        #[source]
        source: Box<CaseError>,
    },
    /// Every axis value is valid alone, but this combination is not.
    #[error("{file}: case {name}")]
    Combination {
        file: PathBuf,
        name: String,
        #[source]
        source: Box<CaseError>,
    },
    /// A malformed `--shard` or `--jobs` value.
    #[error("{0}")]
    Options(String),
}

/// One swept parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// The key as written in the sweep file (`ar`, `fluid.yield_stress`): the results.csv
    /// column and the case-name component.
    pub key: String,
    /// The dotted case path it sets (`scene.ar` for the bare key `ar`).
    pub path: String,
    pub values: Vec<AxisValue>,
}

/// One value of an axis.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisValue {
    /// TOML text of the value, as given to the case override (`1.3`, `"cpu"`).
    pub toml: String,
    /// The value as shown in names and results.csv (strings without quotes).
    pub label: String,
}

/// A parsed sweep file.
#[derive(Clone, Debug)]
pub struct SweepSpec {
    /// The sweep file.
    pub file: PathBuf,
    /// The base case file (resolved against the sweep file's folder).
    pub base: PathBuf,
    /// Text of the base case file.
    pub base_text: String,
    /// Overrides applied to every case, before the axis values.
    pub set: Vec<String>,
    /// Axes in file order.
    pub axes: Vec<Axis>,
    /// Runs per point, each with its own seed ([`replica_seed`]); 1 without `replicas`.
    pub replicas: usize,
    /// Runs stepped together as one batch (`batch = K`; `--batch` overrides it); 1 without.
    pub batch: usize,
}

/// The largest batch a sweep may ask for.
pub const MAX_BATCH: usize = 4096;

/// The most replicas a sweep file may ask for.
pub const MAX_REPLICAS: usize = 10_000;

/// The column (and case-name component) of the replica index when `replicas` > 1.
pub const REPLICA_KEY: &str = "replica";

/// The seed of replica `r` of a point whose case has `scene.seed` = `seed`: replica 0 keeps
/// the seed (so a sweep with `replicas = 1` is the sweep without it); replica r ≥ 1 takes
/// SplitMix64(seed + r·0x9E3779B97F4A7C15) with the top bit cleared (TOML integers are
/// signed 64-bit). SplitMix64 is a bijection, so the replicas of one point have distinct
/// seeds; a collision with replica 0's seed has probability ~N/2^63 and is refused at
/// planning. Reproducible: the same sweep file gives the same seeds on any machine.
pub fn replica_seed(seed: u64, r: usize) -> u64 {
    if r == 0 {
        return seed;
    }
    let mut z = seed.wrapping_add((r as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) & (i64::MAX as u64)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    base: String,
    #[serde(default)]
    set: Vec<String>,
    #[serde(default)]
    axes: toml::Table,
    replicas: Option<i64>,
    batch: Option<i64>,
}

/// The leaves of the `[axes]` table as (key components, value), in file order. A nested table
/// (an unquoted dotted key such as `fluid.yield_stress = [...]`) is walked into; toml's own map
/// is sorted by key, so the order comes from the key spans of a second, spanned parse.
fn axis_leaves(text: &str, axes: &toml::Table) -> Vec<(Vec<String>, toml::Value)> {
    fn spans(t: &toml::de::DeTable<'_>, prefix: &[String], out: &mut Vec<(usize, Vec<String>)>) {
        for (k, v) in t.iter() {
            let mut path = prefix.to_vec();
            path.push(k.get_ref().to_string());
            match v.get_ref() {
                toml::de::DeValue::Table(sub) => spans(sub, &path, out),
                _ => out.push((k.span().start, path)),
            }
        }
    }
    fn values(t: &toml::Table, prefix: &[String], out: &mut Vec<(Vec<String>, toml::Value)>) {
        for (k, v) in t {
            let mut path = prefix.to_vec();
            path.push(k.clone());
            match v {
                toml::Value::Table(sub) => values(sub, &path, out),
                other => out.push((path, other.clone())),
            }
        }
    }
    let mut leaves = Vec::new();
    values(axes, &[], &mut leaves);
    let mut order: Vec<(usize, Vec<String>)> = Vec::new();
    if let Ok(doc) = toml::de::DeTable::parse(text) {
        if let Some(toml::de::DeValue::Table(t)) = doc
            .get_ref()
            .iter()
            .find(|(k, _)| k.get_ref() == "axes")
            .map(|(_, v)| v.get_ref())
        {
            spans(t, &[], &mut order);
        }
    }
    let position = |path: &Vec<String>| {
        order
            .iter()
            .find(|(_, p)| p == path)
            .map_or(usize::MAX, |(s, _)| *s)
    };
    leaves.sort_by_key(|(path, _)| position(path));
    leaves
}

/// `name = n` of a sweep file: 1 when absent, else n in [1, `max`] (`what` says what it
/// counts); the error is the message.
fn count_in(n: Option<i64>, name: &str, max: usize, what: &str) -> Result<usize, String> {
    match n {
        None => Ok(1),
        Some(n) if (1..=max as i64).contains(&n) => Ok(n as usize),
        Some(n) => Err(format!("{name} = {n}: must be in [1, {max}] ({what})")),
    }
}

/// The axes of `[axes]` in file order: each a dotted case path (a bare key means
/// `scene.<key>`) with a non-empty array of distinct values; the error is the message.
fn parse_axes(text: &str, table: &toml::Table) -> Result<Vec<Axis>, String> {
    let mut axes: Vec<Axis> = Vec::new();
    for (components, value) in axis_leaves(text, table) {
        let key = components.join(".");
        let path_of = if components.len() == 1 && !key.contains('.') {
            format!("scene.{key}")
        } else {
            key.clone()
        };
        if key.contains('=') || path_of.split('.').any(|c| c.trim().is_empty()) {
            return Err(format!("axes: `{key}` is not a dotted case path"));
        }
        if let Some(other) = axes.iter().find(|a| a.path == path_of) {
            return Err(format!(
                "axes: `{key}` and `{}` both set `{path_of}`",
                other.key
            ));
        }
        let toml::Value::Array(items) = value else {
            return Err(format!(
                "axes.{key}: expected an array of values, e.g. {key} = [1.5, 2.0]"
            ));
        };
        if items.is_empty() {
            return Err(format!("axes.{key}: the array is empty"));
        }
        let mut values: Vec<AxisValue> = Vec::with_capacity(items.len());
        for item in items {
            let v = AxisValue {
                toml: item.to_string(),
                label: match &item {
                    toml::Value::String(s) => s.clone(),
                    other => other.to_string(),
                },
            };
            if values.iter().any(|w| w.toml == v.toml) {
                return Err(format!("axes.{key}: the value {} is listed twice", v.toml));
            }
            values.push(v);
        }
        axes.push(Axis {
            key,
            path: path_of,
            values,
        });
    }
    Ok(axes)
}

impl SweepSpec {
    /// Reads and parses a sweep file (the base case is read but not yet checked).
    pub fn load(path: &Path) -> Result<SweepSpec, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|source| SweepError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses sweep text; `path` locates the base case and names the file in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<SweepSpec, SweepError> {
        let parse_err = |message: String| SweepError::Parse {
            file: path.to_path_buf(),
            message,
        };
        let raw: RawSpec =
            toml::from_str(text).map_err(|e| parse_err(e.to_string().trim_end().to_string()))?;
        let axes = parse_axes(text, &raw.axes).map_err(parse_err)?;
        let replicas = count_in(
            raw.replicas,
            "replicas",
            MAX_REPLICAS,
            "runs per point, each with its own seed",
        )
        .map_err(parse_err)?;
        let batch = count_in(
            raw.batch,
            "batch",
            MAX_BATCH,
            "runs stepped together as one batch",
        )
        .map_err(parse_err)?;
        if replicas > 1 && axes.iter().any(|a| a.key == REPLICA_KEY) {
            return Err(parse_err(format!(
                "axes.{REPLICA_KEY}: the name is taken by the replica column when replicas > 1"
            )));
        }
        let base = path.parent().unwrap_or(Path::new("")).join(&raw.base);
        let base_text = std::fs::read_to_string(&base).map_err(|source| SweepError::Base {
            file: path.to_path_buf(),
            source: Box::new(CaseError::Io {
                file: base.clone(),
                source,
            }),
        })?;
        Ok(SweepSpec {
            file: path.to_path_buf(),
            base,
            base_text,
            set: raw.set,
            axes,
            replicas,
            batch,
        })
    }

    /// Number of points (the product of the axis lengths; 1 without axes).
    pub fn point_count(&self) -> usize {
        self.axes.iter().map(|a| a.values.len()).product()
    }

    /// The results.csv axis columns: the axis keys, then `replica` when replicas > 1.
    pub fn column_keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = self.axes.iter().map(|a| a.key.clone()).collect();
        if self.replicas > 1 {
            keys.push(REPLICA_KEY.into());
        }
        keys
    }

    /// Number of runs: points × replicas.
    pub fn case_count(&self) -> usize {
        self.point_count() * self.replicas
    }

    /// The value index of each axis for point `index` (mixed radix, last axis fastest).
    pub fn coordinates(&self, index: usize) -> Vec<usize> {
        let mut rest = index;
        let mut c = vec![0; self.axes.len()];
        for (k, axis) in self.axes.iter().enumerate().rev() {
            c[k] = rest % axis.values.len();
            rest /= axis.values.len();
        }
        c
    }

    /// Loads the base case with `set` and `extra` overrides. `run.steps` in either is refused
    /// on a `[flux]` case, as `rockflow run` refuses it.
    fn case_with(&self, extra: &[String]) -> Result<Case, CaseError> {
        use crate::passing::{refuse_steps_on_flux, steps_override};
        let overrides: Vec<String> = self.set.iter().chain(extra).cloned().collect();
        let case = crate::scene::case_from_toml(&self.base_text, &self.base, &overrides)?;
        if let Some(v) = steps_override(&self.set) {
            refuse_steps_on_flux(&self.file, &case, "set run.steps", v)?;
        } else if let Some(v) = steps_override(extra) {
            refuse_steps_on_flux(&self.file, &case, "run.steps", v)?;
        }
        Ok(case)
    }

    /// Expands the spec into cases and references, checking every case. Errors name the sweep
    /// file and, where one value is at fault, its axis key and value.
    pub fn plan(&self) -> Result<SweepPlan, SweepError> {
        self.check_values_alone()?;
        let mut sets = PlanSets {
            cases: Vec::with_capacity(self.case_count()),
            ..Default::default()
        };
        for point in 0..self.point_count() {
            self.plan_point(point, &mut sets)?;
        }
        make_names_unique(&mut sets.cases);
        Ok(SweepPlan {
            spec: self.clone(),
            cases: sets.cases,
            references: sets.references.finish(),
            hydraulic: sets.hydraulic.finish(),
            open: sets.open.finish(),
        })
    }

    /// The base case, each axis value alone on it, and replicas only where a seed is used.
    fn check_values_alone(&self) -> Result<(), SweepError> {
        let base = self.case_with(&[]).map_err(|source| SweepError::Base {
            file: self.file.clone(),
            source: Box::new(source),
        })?;
        for axis in &self.axes {
            for v in &axis.values {
                self.case_with(&[format!("{}={}", axis.path, v.toml)])
                    .map_err(|source| SweepError::Axis {
                        file: self.file.clone(),
                        key: axis.key.clone(),
                        value: v.toml.clone(),
                        source: Box::new(source),
                    })?;
            }
        }
        if self.replicas > 1 && base.scene.kind == crate::case::SceneKind::None {
            return Err(SweepError::Parse {
                file: self.file.clone(),
                message: format!(
                    "replicas = {}: the replicas differ only in scene.seed, which a case without a generated scene (scene.kind = \"none\") does not use",
                    self.replicas
                ),
            });
        }
        Ok(())
    }

    /// Plans the replicas of point `point`: its cases and the references they use.
    fn plan_point(&self, point: usize, sets: &mut PlanSets) -> Result<(), SweepError> {
        let coords = self.coordinates(point);
        let point_values: Vec<(String, String)> = self
            .axes
            .iter()
            .zip(&coords)
            .map(|(a, &c)| (a.key.clone(), a.values[c].label.clone()))
            .collect();
        let point_overrides: Vec<String> = self
            .axes
            .iter()
            .zip(&coords)
            .map(|(a, &c)| format!("{}={}", a.path, a.values[c].toml))
            .collect();
        let point_error = |source: CaseError| self.combination(case_name(&point_values), source);
        let point_case = self.case_with(&point_overrides).map_err(point_error)?;
        // The replicas share replica 0's no-rock reference.
        let reference = reference_case(&point_case, &self.file).map_err(point_error)?;
        let seed = point_case.scene.seed;
        let mut seeds: Vec<u64> = Vec::with_capacity(self.replicas);
        for r in 0..self.replicas {
            let index = point * self.replicas + r;
            let mut values = point_values.clone();
            let mut overrides = point_overrides.clone();
            if self.replicas > 1 {
                values.push((REPLICA_KEY.into(), r.to_string()));
                let s = replica_seed(seed, r);
                if seeds.contains(&s) {
                    return Err(point_error(CaseError::Invalid {
                        file: self.file.clone(),
                        field: "replicas".into(),
                        value: self.replicas.to_string(),
                        reason: format!("replica {r}'s seed {s} repeats an earlier replica's"),
                    }));
                }
                seeds.push(s);
                overrides.push(format!("scene.seed={s}"));
            }
            let case = if r == 0 {
                point_case.clone()
            } else {
                self.case_with(&overrides)
                    .map_err(|e| self.combination(case_name(&values), e))?
            };
            self.plan_case(index, values, case, &reference, sets)?;
        }
        Ok(())
    }

    /// Adds case `index` and its references (the no-rock `reference`, the hydraulic one and
    /// the open channel) to `sets`.
    fn plan_case(
        &self,
        index: usize,
        values: Vec<(String, String)>,
        case: Case,
        reference: &Case,
        sets: &mut PlanSets,
    ) -> Result<(), SweepError> {
        let raw_name = case_name(&values);
        let combination = |source: CaseError| self.combination(raw_name.clone(), source);
        let text = case_text(&case, &self.file)?;
        let rf = sets.references.add(reference.clone(), index, &self.file)?;
        // The open channel is the hydraulic case without its rocks (`open_case`).
        let hyd_case = hydraulic_case(&case, &self.file).map_err(combination)?;
        let open_case = reference_case(&hyd_case, &self.file).map_err(combination)?;
        let h = sets.hydraulic.add(hyd_case, index, &self.file)?;
        let o = sets.open.add(open_case, index, &self.file)?;
        sets.cases.push(PlannedCase {
            index,
            name: raw_name,
            values,
            hash: full_hash(&text),
            case,
            text,
            reference: rf,
            hydraulic: h,
            open: o,
        });
        Ok(())
    }

    /// A case of the sweep that is not valid, named.
    fn combination(&self, name: String, source: CaseError) -> SweepError {
        SweepError::Combination {
            file: self.file.clone(),
            name,
            source: Box::new(source),
        }
    }
}

/// What [`SweepSpec::plan`] collects.
#[derive(Default)]
struct PlanSets {
    cases: Vec<PlannedCase>,
    references: ReferenceSet,
    hydraulic: ReferenceSet,
    open: ReferenceSet,
}

/// Distinct reference runs by canonical case text, in order of first use.
#[derive(Default)]
struct ReferenceSet {
    list: Vec<PlannedReference>,
    by_text: HashMap<String, usize>,
}

impl ReferenceSet {
    /// The index of `case`'s reference (added when new); records that case `index` uses it.
    fn add(&mut self, case: Case, index: usize, file: &Path) -> Result<usize, SweepError> {
        let text = case_text(&case, file)?;
        let list = &mut self.list;
        let r = *self.by_text.entry(text.clone()).or_insert_with(|| {
            list.push(PlannedReference {
                id: short_hash(&text),
                hash: full_hash(&text),
                case,
                text,
                cases: Vec::new(),
            });
            list.len() - 1
        });
        self.list[r].cases.push(index);
        Ok(r)
    }

    /// The references; two texts with one short hash would share a folder: lengthened.
    fn finish(mut self) -> Vec<PlannedReference> {
        let mut seen: HashMap<String, usize> = HashMap::new();
        for r in &self.list {
            *seen.entry(r.id.clone()).or_default() += 1;
        }
        for r in &mut self.list {
            if seen[&r.id] > 1 {
                r.id = r.hash.clone();
            }
        }
        self.list
    }
}

/// A sweep expanded: every case and every distinct reference.
#[derive(Clone, Debug)]
pub struct SweepPlan {
    pub spec: SweepSpec,
    /// In index order.
    pub cases: Vec<PlannedCase>,
    /// No-rock references, in order of first use.
    pub references: Vec<PlannedReference>,
    /// Hydraulic references (the rocks, no moving discs), in order of first use: they depend
    /// only on the geometry, Gn and the fluid, so cases differing only in φ_s or the seed
    /// share one.
    pub hydraulic: Vec<PlannedReference>,
    /// Open-channel references (no rocks, no moving discs), in order of first use: PF_hyd is
    /// the hydraulic reference against its open channel. Shared like the hydraulic ones.
    pub open: Vec<PlannedReference>,
}

/// One case of the sweep.
#[derive(Clone, Debug)]
pub struct PlannedCase {
    /// Position in the product (stable while the axes are unchanged).
    pub index: usize,
    /// `ar=1.3_phi_s=0.25_gn=67`, sanitised for file names; the folder under `cases/`.
    pub name: String,
    /// (axis key, value label), in axis order.
    pub values: Vec<(String, String)>,
    pub case: Case,
    /// Canonical TOML of the case (`toml::to_string`), written to `case.toml`.
    pub text: String,
    /// Hash of `text`, stored in result.json: a result of a different case is not reused.
    pub hash: String,
    /// Index into [`SweepPlan::references`].
    pub reference: usize,
    /// Index into [`SweepPlan::hydraulic`].
    pub hydraulic: usize,
    /// Index into [`SweepPlan::open`].
    pub open: usize,
}

/// A reference run (the case without rocks, or the hydraulic one: its rocks without moving
/// discs), shared by all cases with the same reference text.
#[derive(Clone, Debug)]
pub struct PlannedReference {
    /// Short hash of `text`: the folder under `references/`.
    pub id: String,
    /// Full hash of `text`.
    pub hash: String,
    pub case: Case,
    pub text: String,
    /// Indices of the cases that use it.
    pub cases: Vec<usize>,
}

fn case_text(case: &Case, file: &Path) -> Result<String, SweepError> {
    toml::to_string(case).map_err(|e| SweepError::Parse {
        file: file.to_path_buf(),
        message: format!("internal error: a case cannot be written as TOML: {e}"),
    })
}

/// 64-bit FNV-1a of `text` as 16 hex digits (stable across platforms and Rust versions, unlike
/// `DefaultHasher`).
pub fn full_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The first 10 hex digits of [`full_hash`].
pub fn short_hash(text: &str) -> String {
    full_hash(text)[..10].to_string()
}

/// `key=value` pairs joined by `_`, sanitised: characters other than ASCII letters, digits and
/// `. _ = + -` become `-`. Without axes the one case is called `base`. Names longer than 150
/// characters are cut and end in a hash of the full name.
pub fn case_name(values: &[(String, String)]) -> String {
    if values.is_empty() {
        return "base".into();
    }
    let raw = values
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join("_");
    let mut name: String = raw
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._=+-".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect();
    if name.starts_with('.') {
        name.insert(0, '_');
    }
    if name.len() > 150 {
        name.truncate(133);
        name = format!("{name}_{}", short_hash(&raw));
    }
    name
}

/// Sanitising can map two cases onto one name (`a b` and `a/b`): those get `_#<index>`.
fn make_names_unique(cases: &mut [PlannedCase]) {
    let mut count: HashMap<String, usize> = HashMap::new();
    for c in cases.iter() {
        *count.entry(c.name.clone()).or_default() += 1;
    }
    for c in cases.iter_mut() {
        if count[&c.name] > 1 {
            c.name = format!("{}_#{}", c.name, c.index);
        }
    }
}

/// `--shard I/N`: run the cases with index % N == I − 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 1-based.
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub fn contains(&self, case_index: usize) -> bool {
        case_index % self.count == self.index - 1
    }
}

impl std::str::FromStr for Shard {
    type Err = SweepError;
    fn from_str(s: &str) -> Result<Self, SweepError> {
        let bad = || {
            SweepError::Options(format!(
                "--shard {s}: expected I/N with 1 ≤ I ≤ N, e.g. 2/4"
            ))
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || count == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}
