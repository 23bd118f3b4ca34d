//! Per-channel fluxes of a rockfill (paper §4.2): every throat between neighbouring rocks (or
//! a rock and a side wall), found automatically by `scene::generate::find_throats` (disc
//! rocks) or `find_polygon_throats` (polygon rocks, when no disc rock is given), gets its
//! fluid flux ∫(1 − ε)·u·n ds along the throat segment and its solid flux (signed disc area
//! whose centre crosses the segment, per step), so the output names the "main stream" and
//! "tributary" channels. The normal n points downstream (−y; +x for a vertical throat).

use crate::backend::Solver;
use crate::coupling::FluxProbe;
use crate::domain::Axis;
use crate::scene::generate::{find_polygon_throats, find_throats, Disc, Side, Throat};
use crate::scene::polygon::Polygon;
use serde::Serialize;

/// How far the flux line runs into a rock past its surface (cells): covered cells within
/// about a cell of the surface are only partly solid.
const ROCK_EDGE: f64 = 1.5;

/// One row of `channels.csv` (lattice units).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ChannelFlux {
    pub id: usize,
    pub between: String,
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
    pub width: f64,
    /// width / moving-disc diameter.
    pub ar: f64,
    pub q_f: f64,
    pub q_s: f64,
    pub q_total: f64,
    /// "main" when it carries at least half the largest channel's flux, else "tributary".
    pub role: String,
}

/// Accumulates the fluxes through every throat.
pub struct ChannelMeter {
    throats: Vec<Throat>,
    normals: Vec<[f64; 2]>,
    /// Each throat's flux probe (index in the solver's probes).
    probes: Vec<usize>,
    diameter: f64,
    period_y: Option<f64>,
    warmup: u64,
    last_pos: Vec<Option<[f64; 2]>>,
    areas: Vec<f64>,
    q_f_sum: Vec<f64>,
    fluid_samples: u64,
    solid_area: Vec<f64>,
    first_counted: Option<u64>,
    last_counted: u64,
    /// The throats near each point (the disc-crossing test's cell list).
    bins: super::throat_bins::ThroatBins,
}

/// What a checkpoint keeps of a [`ChannelMeter`]: the accumulators and each disc's last
/// sampled position (the throats follow from the fixed rocks).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChannelMeterState {
    last_pos: Vec<Option<[f64; 2]>>,
    q_f_sum: Vec<f64>,
    fluid_samples: u64,
    solid_area: Vec<f64>,
    first_counted: Option<u64>,
    last_counted: u64,
}

impl ChannelMeter {
    pub fn save(&self) -> ChannelMeterState {
        ChannelMeterState {
            last_pos: self.last_pos.clone(),
            q_f_sum: self.q_f_sum.clone(),
            fluid_samples: self.fluid_samples,
            solid_area: self.solid_area.clone(),
            first_counted: self.first_counted,
            last_counted: self.last_counted,
        }
    }

    /// Continues from `state`, which must be of a meter with the same throats and discs.
    pub fn restore(&mut self, state: &ChannelMeterState) -> anyhow::Result<()> {
        if state.last_pos.len() != self.last_pos.len() || state.q_f_sum.len() != self.q_f_sum.len()
        {
            anyhow::bail!(
                "the saved channel meter has {} discs and {} throats, the case {} and {}",
                state.last_pos.len(),
                state.q_f_sum.len(),
                self.last_pos.len(),
                self.q_f_sum.len()
            );
        }
        self.last_pos.clone_from(&state.last_pos);
        self.q_f_sum.clone_from(&state.q_f_sum);
        self.fluid_samples = state.fluid_samples;
        self.solid_area.clone_from(&state.solid_area);
        self.first_counted = state.first_counted;
        self.last_counted = state.last_counted;
        Ok(())
    }
}

/// The unit normal of a throat's segment that points downstream (−y; a vertical
/// segment's points +x), the sign of the flux through it.
fn downstream_normal(t: &Throat) -> [f64; 2] {
    let (tx, ty) = (t.p1[0] - t.p0[0], t.p1[1] - t.p0[1]);
    let len = (tx * tx + ty * ty).sqrt().max(1e-12);
    let n = [ty / len, -tx / len];
    if n[1] > 1e-12 || (n[1].abs() <= 1e-12 && n[0] < 0.0) {
        [-n[0], -n[1]]
    } else {
        n
    }
}

fn side_name(s: Side) -> String {
    match s {
        Side::Rock(i) => format!("rock {i}"),
        Side::LeftWall => "left wall".into(),
        Side::RightWall => "right wall".into(),
    }
}

impl ChannelMeter {
    /// `rocks` are the fixed discs (their indices in `fixed` order name the channels); without
    /// any, the `polygons` are the rocks (`find_polygon_throats`, named by their order).
    /// Throats wider than `max_width` are not channels. Registers one flux probe per throat.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        solver: &mut dyn Solver,
        fixed: &[bool],
        polygons: &[Polygon],
        grid: (usize, usize),
        period_y: bool,
        diameter: f64,
        max_width: f64,
        warmup: u64,
    ) -> anyhow::Result<Option<Self>> {
        let rows = solver.particle_rows();
        let radii = solver.particle_radii();
        let rocks: Vec<Disc> = rows
            .iter()
            .zip(&radii)
            .zip(fixed)
            .filter(|(_, &f)| f)
            .map(|((r, &radius), _)| Disc {
                x: r.pos[0],
                y: r.pos[1],
                radius,
            })
            .collect();
        let (nx, ny) = (grid.0 as f64, grid.1 as f64);
        let throats = if !rocks.is_empty() {
            find_throats(&rocks, nx, ny, period_y, max_width)
        } else if !polygons.is_empty() {
            find_polygon_throats(polygons, nx, ny, period_y, max_width)
        } else {
            return Ok(None);
        };
        let normals: Vec<[f64; 2]> = throats.iter().map(downstream_normal).collect();
        let k = throats.len();
        // Bins of two moving-disc diameters (at least 8 cells): a disc moves far less per
        // sample.
        let bins = super::throat_bins::ThroatBins::new(
            &throats,
            nx,
            ny,
            period_y,
            (2.0 * diameter).max(8.0),
        );
        let mut probes = Vec::with_capacity(k);
        for (t, n) in throats.iter().zip(&normals) {
            let probe = FluxProbe::Cells {
                cells: throat_pieces(t, grid),
                normal: *n,
            };
            probes.push(solver.add_probe(probe)?);
        }
        Ok(Some(Self {
            throats,
            normals,
            probes,
            diameter,
            period_y: period_y.then_some(ny),
            warmup,
            last_pos: rows
                .iter()
                .zip(fixed)
                .map(|(r, &f)| (!f).then_some(r.pos))
                .collect(),
            areas: radii.iter().map(|r| std::f64::consts::PI * r * r).collect(),
            q_f_sum: vec![0.0; k],
            fluid_samples: 0,
            solid_area: vec![0.0; k],
            first_counted: None,
            last_counted: 0,
            bins,
        }))
    }

    pub fn throat_count(&self) -> usize {
        self.throats.len()
    }

    /// Counts disc crossings since the last call (every call), and with `fluid` also samples
    /// the fluid flux through each throat (a whole-field read).
    pub fn sample(
        &mut self,
        step: u64,
        solver: &mut dyn Solver,
        fluid: bool,
    ) -> anyhow::Result<()> {
        let counting = step > self.warmup;
        if counting && self.first_counted.is_none() {
            self.first_counted = Some(step);
        }
        let rows = solver.particle_rows();
        for (k, r) in rows.iter().enumerate() {
            let Some(prev) = self.last_pos[k] else {
                continue;
            };
            let mut d = [r.pos[0] - prev[0], r.pos[1] - prev[1]];
            if let Some(p) = self.period_y {
                d[1] = Axis::periodic(p).min_image(d[1]);
            }
            if counting {
                let all: Vec<u32>;
                let near = match self.bins.candidates(prev, d) {
                    Some(c) => c,
                    None => {
                        all = (0..self.throats.len() as u32).collect();
                        &all
                    }
                };
                for &t in near {
                    let t = t as usize;
                    let n = self.normals[t];
                    if self.crossing(prev, d, &self.throats[t]) {
                        let sign = (d[0] * n[0] + d[1] * n[1]).signum();
                        self.solid_area[t] += sign * self.areas[k];
                    }
                }
            }
            self.last_pos[k] = Some(r.pos);
        }
        if counting {
            self.last_counted = step;
        }
        if counting && fluid {
            let q = solver.probe_fluxes()?;
            for (sum, &p) in self.q_f_sum.iter_mut().zip(&self.probes) {
                *sum += q[p];
            }
            self.fluid_samples += 1;
        }
        Ok(())
    }

    /// Whether the straight path p → p + d crosses the throat (or a periodic image of it).
    fn crossing(&self, p: [f64; 2], d: [f64; 2], t: &Throat) -> bool {
        let h = self.period_y.unwrap_or(0.0);
        let images = if self.period_y.is_some() { 3 } else { 1 };
        [0.0, -h, h][..images].iter().any(|&sh| {
            let a = [t.p0[0], t.p0[1] + sh];
            let b = [t.p1[0], t.p1[1] + sh];
            segments_cross(p, d, a, b)
        })
    }

    /// The channel table, with roles.
    pub fn finish(&self) -> Vec<ChannelFlux> {
        let steps = self
            .first_counted
            .map_or(0, |f| self.last_counted.saturating_sub(f));
        let mut out: Vec<ChannelFlux> = self
            .throats
            .iter()
            .enumerate()
            .map(|(id, t)| {
                let q_f = if self.fluid_samples > 0 {
                    self.q_f_sum[id] / self.fluid_samples as f64
                } else {
                    0.0
                };
                let q_s = if steps > 0 {
                    self.solid_area[id] / steps as f64
                } else {
                    0.0
                };
                ChannelFlux {
                    id,
                    between: format!("{} – {}", side_name(t.a), side_name(t.b)),
                    x0: t.p0[0],
                    y0: t.p0[1],
                    x1: t.p1[0],
                    y1: t.p1[1],
                    width: t.width,
                    ar: t.width / self.diameter,
                    q_f,
                    q_s,
                    q_total: q_f + q_s,
                    role: String::new(),
                }
            })
            .collect();
        let max = out.iter().map(|c| c.q_total).fold(0.0f64, f64::max);
        for c in &mut out {
            c.role = if max > 0.0 && c.q_total >= 0.5 * max {
                "main".into()
            } else {
                "tributary".into()
            };
        }
        out
    }
}

/// The cells a throat's flux line samples, with their lengths: the segment between the two
/// sides, extended past a rock's surface (not through a wall) to catch its partially covered
/// cells, which still pass fluid weighted by (1 − ε), cut into pieces of at most ¼ cell.
fn throat_pieces(throat: &Throat, (nx, ny): (usize, usize)) -> Vec<(usize, f64)> {
    let len = throat.width.max(1e-12);
    let u = [
        (throat.p1[0] - throat.p0[0]) / len,
        (throat.p1[1] - throat.p0[1]) / len,
    ];
    let reach = |side: Side| match side {
        Side::Rock(_) => ROCK_EDGE,
        _ => 0.0,
    };
    let (e0, e1) = (reach(throat.a), reach(throat.b));
    let start = [throat.p0[0] - e0 * u[0], throat.p0[1] - e0 * u[1]];
    let total = len + e0 + e1;
    let pieces = (total / 0.25).ceil().max(1.0) as usize;
    let ds = total / pieces as f64;
    (0..pieces)
        .map(|s| {
            let f = (s as f64 + 0.5) * ds;
            let x = start[0] + f * u[0];
            let y = start[1] + f * u[1];
            let xi = (x.floor().max(0.0) as usize).min(nx - 1);
            let yi = (y.floor() as i64).rem_euclid(ny as i64) as usize;
            (xi + nx * yi, ds)
        })
        .collect()
}

/// Whether the path p → p + d (end excluded) crosses the closed segment a–b.
pub(super) fn segments_cross(p: [f64; 2], d: [f64; 2], a: [f64; 2], b: [f64; 2]) -> bool {
    let e = [b[0] - a[0], b[1] - a[1]];
    let den = d[0] * e[1] - d[1] * e[0];
    if den.abs() < 1e-15 {
        return false;
    }
    let w = [a[0] - p[0], a[1] - p[1]];
    let t = (w[0] * e[1] - w[1] * e[0]) / den;
    let s = (w[0] * d[1] - w[1] * d[0]) / den;
    (0.0..1.0).contains(&t) && (0.0..=1.0).contains(&s)
}

#[cfg(test)]
mod tests {
    use super::segments_cross;

    #[test]
    fn segment_crossings() {
        // A path straight down through a horizontal throat from (5, 1) to (15, 1).
        assert!(segments_cross(
            [10.0, 2.0],
            [0.0, -2.0],
            [5.0, 1.0],
            [15.0, 1.0]
        ));
        // Stopping short, passing beside it, or moving along it: no crossing.
        assert!(!segments_cross(
            [10.0, 2.0],
            [0.0, -0.5],
            [5.0, 1.0],
            [15.0, 1.0]
        ));
        assert!(!segments_cross(
            [20.0, 2.0],
            [0.0, -2.0],
            [5.0, 1.0],
            [15.0, 1.0]
        ));
        assert!(!segments_cross(
            [6.0, 1.0],
            [2.0, 0.0],
            [5.0, 1.0],
            [15.0, 1.0]
        ));
    }
}
