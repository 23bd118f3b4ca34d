//! Turns lattice fields into the run's files, in case units: `fields/*.vti` and `frames/*.png`.

use super::{frame_text, png, vti, FieldArray, Fields, OutputError, Precision};
use crate::fluid::macroscopic::Macroscopic;
use crate::units::Units;
use std::path::{Path, PathBuf};

/// Writes one run's field and frame files under `out_dir`.
pub struct FieldWriter {
    pub out_dir: PathBuf,
    pub nx: usize,
    pub ny: usize,
    pub units: Units,
    pub precision: Precision,
    /// Lattice solid fraction per cell (empty when none).
    pub solid_fraction: Vec<f32>,
    /// Whether the yielded map means anything (a fluid with a yield stress).
    pub has_yield_stress: bool,
    /// Discs to outline on the frames (x, y, radius in cells).
    pub discs: Vec<png::Disc>,
    /// Frames at one pixel per cell or more, however large the grid (`run.frames_full_size`).
    pub full_size_frames: bool,
}

impl FieldWriter {
    fn fields(&self, m: &Macroscopic) -> Fields {
        let u = &self.units;
        let n = self.nx * self.ny;
        let scalar = |name: &str, data: Vec<f64>| FieldArray {
            name: name.into(),
            components: 1,
            data,
        };
        let velocity = m
            .velocity
            .iter()
            .flat_map(|v| [u.to_case_velocity(v[0]), u.to_case_velocity(v[1]), 0.0])
            .collect();
        let solid = if self.solid_fraction.is_empty() {
            vec![0.0; n]
        } else {
            self.solid_fraction.iter().map(|&e| e as f64).collect()
        };
        Fields {
            nx: self.nx,
            ny: self.ny,
            spacing: u.dx,
            origin: [0.0, 0.0],
            precision: self.precision,
            arrays: vec![
                scalar(
                    "density",
                    m.density.iter().map(|&r| u.to_case_density(r)).collect(),
                ),
                FieldArray {
                    name: "velocity".into(),
                    components: 3,
                    data: velocity,
                },
                scalar(
                    "viscosity",
                    m.viscosity
                        .iter()
                        .map(|&v| u.to_case_kinematic_viscosity(v))
                        .collect(),
                ),
                scalar(
                    "shear_rate",
                    m.shear_rate.iter().map(|&g| u.to_case_rate(g)).collect(),
                ),
                scalar(
                    "yielded",
                    m.yielded
                        .iter()
                        .map(|&y| if y { 1.0 } else { 0.0 })
                        .collect(),
                ),
                scalar("solid_fraction", solid),
            ],
        }
    }

    /// `fields/<name>.vti`.
    pub fn write_fields(&self, name: &str, m: &Macroscopic) -> Result<PathBuf, OutputError> {
        let path = self.out_dir.join("fields").join(format!("{name}.vti"));
        vti::write_vti(&path, &self.fields(m))?;
        Ok(path)
    }

    fn style<'a>(&'a self, legend: png::FrameLegend<'a>) -> png::FrameStyle<'a> {
        png::FrameStyle {
            discs: &self.discs,
            full_size: self.full_size_frames,
            legend: Some(legend),
        }
    }

    /// "step 1200   t = 0.6 s": the stamp of a frame, in the case's time unit.
    fn stamp(&self, step: u64) -> String {
        let t = self.units.to_case_time(step as f64);
        let unit = self.units.unit_name("time");
        format!("step {step}   t = {} {unit}", frame_text::format_value(t))
    }

    /// `frames/velocity_<step>.png` and, for a Bingham fluid, `frames/yielded_<step>.png`,
    /// each with its scale and the step stamp.
    pub fn write_frames(&self, step: u64, m: &Macroscopic) -> Result<(), OutputError> {
        let dir = self.out_dir.join("frames");
        let stamp = self.stamp(step);
        let speed_label = format!("|u| ({})", self.units.unit_name("velocity"));
        let speed: Vec<f64> = m
            .velocity
            .iter()
            .map(|v| self.units.to_case_velocity(v[0].hypot(v[1])))
            .collect();
        let vmax = speed.iter().copied().fold(0.0, f64::max);
        let solid = Some(m.solid.as_slice());
        png::write_scalar_png_with_discs(
            &frame_path(&dir, "velocity", step),
            self.nx,
            self.ny,
            &speed,
            solid,
            (0.0, if vmax > 0.0 { vmax } else { 1.0 }),
            self.style(png::FrameLegend {
                quantity: &speed_label,
                stamp: &stamp,
            }),
        )?;
        if self.has_yield_stress {
            png::write_yielded_png_with_discs(
                &frame_path(&dir, "yielded", step),
                self.nx,
                self.ny,
                &m.yielded,
                solid,
                self.style(png::FrameLegend {
                    quantity: "",
                    stamp: &stamp,
                }),
            )?;
        }
        Ok(())
    }
}

/// `<quantity>_<step, 8 digits>.png` (what `rockflow animate` reads back).
pub fn frame_path(dir: &Path, kind: &str, step: u64) -> PathBuf {
    dir.join(format!("{kind}_{step:08}.png"))
}
