//! PNG charts of a run's `particles.csv`: x(t), y(t), vx(t) and vy(t), one line per particle,
//! in the style of the trajectory and velocity plots of settling-particle papers.
//!
//! Drawing is done by `plotters` into an in-memory RGB buffer, which is PNG-encoded with `image`
//! and written atomically. Text uses the DejaVu Sans font compiled into the binary
//! (`assets/fonts/DejaVuSans.ttf`, rendered by `ab_glyph`), so no system font or fontconfig is
//! needed: charts look the same on a bare CI machine as on a desktop.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{bail, Context};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

/// Width of every chart, pixels.
pub const WIDTH: u32 = 1024;
/// Height of every chart, pixels.
pub const HEIGHT: u32 = 768;

/// Particles beyond this many are still drawn, but the legend lists only the first this-many
/// and then "(+N more not listed)" (a legend of hundreds of entries would cover the chart).
pub const MAX_LEGEND_ENTRIES: usize = 16;

/// The font family name the bundled font is registered under.
pub(crate) const FONT_FAMILY: &str = "sans-serif";
use crate::output::frame_text::FONT_BYTES;

/// Line colours, in particle-id order (the Tableau 10 palette), repeated past ten particles.
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// The colour (RGB) of the `index`-th particle series, counting particles in increasing id
/// order from 0.
pub fn series_color(index: usize) -> [u8; 3] {
    PALETTE[index % PALETTE.len()]
}

/// One sample of one particle: the columns that are plotted.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sample {
    t: f64,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
}

/// One chart: file name, caption, y-axis label and which quantity it shows.
struct ChartSpec {
    file: &'static str,
    caption: &'static str,
    y_label: &'static str,
    value: fn(&Sample) -> f64,
}

const CHARTS: [ChartSpec; 4] = [
    ChartSpec {
        file: "x_t.png",
        caption: "Particle position x(t)",
        y_label: "x (case length units)",
        value: |s| s.x,
    },
    ChartSpec {
        file: "y_t.png",
        caption: "Particle position y(t)",
        y_label: "y (case length units)",
        value: |s| s.y,
    },
    ChartSpec {
        file: "vx_t.png",
        caption: "Particle velocity vx(t)",
        y_label: "vx (case velocity units)",
        value: |s| s.vx,
    },
    ChartSpec {
        file: "vy_t.png",
        caption: "Particle velocity vy(t)",
        y_label: "vy (case velocity units)",
        value: |s| s.vy,
    },
];

/// Reads `csv` (a rockflow `particles.csv`) and writes `x_t.png`, `y_t.png`, `vx_t.png` and
/// `vy_t.png` into `out_dir` (created if needed), each a [`WIDTH`]×[`HEIGHT`] chart with one
/// line per particle id against time. Returns the written paths in that order.
///
/// Only the columns `time,id,x,y,vx,vy` are used; they may appear in any order and other
/// columns are ignored. Non-finite values (a diverged run) are left out of the lines.
///
/// Errors (each naming `csv`, a [`BadPlotInput`]): the file cannot be read, a column is
/// missing, a value does not parse, or there are no data rows. An `out_dir` that is a file is
/// an [`crate::output::out_dir::OutDirError`].
pub fn plot_particles(csv: &Path, out_dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let particles = read_input(csv, "particles", parse_particles)?;
    crate::output::out_dir::check(out_dir)?;
    ensure_font()?;
    let mut written = Vec::with_capacity(CHARTS.len());
    for spec in &CHARTS {
        let path = out_dir.join(spec.file);
        let png = render_chart(spec, &particles)
            .with_context(|| format!("drawing {} from {}", spec.file, csv.display()))?;
        crate::output::atomic::write_atomic(&path, &png)?;
        written.push(path);
    }
    Ok(written)
}

/// A CSV that cannot be read or parsed: bad input (exit 2). The message names the file and
/// what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadPlotInput(pub String);

/// Reads and parses the `what` file `csv` (`particles`, `channels`); any failure is a
/// [`BadPlotInput`] naming the file.
pub(crate) fn read_input<T>(
    csv: &Path,
    what: &str,
    parse: impl FnOnce(&str) -> anyhow::Result<T>,
) -> Result<T, BadPlotInput> {
    let text = std::fs::read_to_string(csv)
        .map_err(|e| BadPlotInput(format!("cannot read {what} file {}: {e}", csv.display())))?;
    parse(&text).map_err(|e| BadPlotInput(format!("bad {what} file {}: {e:#}", csv.display())))
}

/// Registers the bundled font with plotters once per process.
pub(crate) fn ensure_font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES)
                .map_err(|_| "the bundled font DejaVuSans.ttf could not be loaded".to_string())
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

/// Parses the CSV text into samples per particle id, each sorted by time.
fn parse_particles(text: &str) -> anyhow::Result<BTreeMap<u64, Vec<Sample>>> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let Some((_, header)) = lines.next() else {
        bail!("the file is empty (expected a header `step,time,id,x,y,vx,vy,...`)");
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| {
        names.iter().position(|n| *n == name).with_context(|| {
            format!("missing column `{name}` in the header `{header}` (expected step,time,id,x,y,vx,vy,...)")
        })
    };
    let (ct, cid, cx, cy, cvx, cvy) = (
        column("time")?,
        column("id")?,
        column("x")?,
        column("y")?,
        column("vx")?,
        column("vy")?,
    );

    let mut particles: BTreeMap<u64, Vec<Sample>> = BTreeMap::new();
    for (line_no, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            bail!(
                "line {line_no}: {} fields, but the header has {}",
                fields.len(),
                names.len()
            );
        }
        let num = |c: usize| -> anyhow::Result<f64> {
            fields[c].parse::<f64>().with_context(|| {
                format!(
                    "line {line_no}: `{}` is not a number (column `{}`)",
                    fields[c], names[c]
                )
            })
        };
        let id = parse_id(fields[cid])
            .with_context(|| format!("line {line_no}: `{}` is not a particle id", fields[cid]))?;
        let sample = Sample {
            t: num(ct)?,
            x: num(cx)?,
            y: num(cy)?,
            vx: num(cvx)?,
            vy: num(cvy)?,
        };
        particles.entry(id).or_default().push(sample);
    }
    if particles.is_empty() {
        bail!("no particle rows after the header");
    }
    for samples in particles.values_mut() {
        samples.sort_by(|a, b| a.t.total_cmp(&b.t));
    }
    Ok(particles)
}

/// A particle id: a non-negative integer (also accepted as `3.0`, as some tools write it).
fn parse_id(s: &str) -> Option<u64> {
    s.parse::<u64>().ok().or_else(|| {
        let v = s.parse::<f64>().ok()?;
        (v >= 0.0 && v.fract() == 0.0 && v <= u64::MAX as f64).then_some(v as u64)
    })
}

/// The finite min..max of `values`, widened so that a constant series still gets an axis and
/// the lines do not touch the frame. `None` when no value is finite.
fn axis_range(values: impl Iterator<Item = f64>, margin: f64) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold(None, |acc: Option<(f64, f64)>, v| {
            Some(acc.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))))
        })?;
    let span = hi - lo;
    if span > 0.0 && span.is_finite() {
        Some((lo - margin * span, hi + margin * span))
    } else {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        Some((lo - pad, hi + pad))
    }
}

/// A tick label: plotters' shortest representation (scientific notation for very small or
/// large magnitudes), with rounding noise around zero (`-1e-17`, shown as "-0.0") snapped to 0.
fn tick_label(v: f64, axis_span: f64) -> String {
    if v.abs() <= axis_span.abs() * 1e-9 {
        "0".to_string()
    } else {
        plotters::data::float::pretty_print_float(v, true)
    }
}

/// Draws one chart and returns it PNG-encoded.
fn render_chart(
    spec: &ChartSpec,
    particles: &BTreeMap<u64, Vec<Sample>>,
) -> anyhow::Result<Vec<u8>> {
    let all = || particles.values().flatten();
    let (t0, t1) = axis_range(all().map(|s| s.t), 0.0).unwrap_or((0.0, 1.0));
    let (v0, v1) = axis_range(all().map(spec.value), 0.05).unwrap_or((-1.0, 1.0));

    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(spec.caption, (FONT_FAMILY, 30))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(100)
            .build_cartesian_2d(t0..t1, v0..v1)?;
        let (t_span, v_span) = (t1 - t0, v1 - v0);
        let x_tick = move |v: &f64| tick_label(*v, t_span);
        let y_tick = move |v: &f64| tick_label(*v, v_span);
        chart
            .configure_mesh()
            .x_label_formatter(&x_tick)
            .y_label_formatter(&y_tick)
            .x_desc("time t (case time units)")
            .y_desc(spec.y_label)
            .axis_desc_style((FONT_FAMILY, 22))
            .label_style((FONT_FAMILY, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;

        for (index, (id, samples)) in particles.iter().enumerate() {
            let [r, g, b] = series_color(index);
            let colour = RGBColor(r, g, b);
            let style = colour.stroke_width(2);
            // A non-finite value breaks the line rather than being drawn through.
            let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for s in samples {
                let p = (s.t, (spec.value)(s));
                if p.0.is_finite() && p.1.is_finite() {
                    segments.last_mut().expect("never empty").push(p);
                } else if !segments.last().expect("never empty").is_empty() {
                    segments.push(Vec::new());
                }
            }
            for (k, segment) in segments.into_iter().enumerate() {
                let series = chart.draw_series(LineSeries::new(segment, style))?;
                if k == 0 && index < MAX_LEGEND_ENTRIES {
                    series
                        .label(format!("particle {id}"))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                        });
                }
            }
        }
        if particles.len() > MAX_LEGEND_ENTRIES {
            let more = particles.len() - MAX_LEGEND_ENTRIES;
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                .label(format!("(+{more} more not listed)"));
        }
        chart
            .configure_series_labels()
            .label_font((FONT_FAMILY, 18))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
        root.present()?;
    }

    encode_png(buf)
}

/// PNG bytes of a WIDTH × HEIGHT RGB chart buffer (shared with the sweep plots).
pub(crate) fn encode_png(buf: Vec<u8>) -> anyhow::Result<Vec<u8>> {
    let image = image::RgbImage::from_raw(WIDTH, HEIGHT, buf)
        .context("internal error: chart buffer has the wrong size")?;
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("PNG encoding failed")?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_e_notation_and_sorts_by_time() {
        let csv = "step,time,id,x,y,vx,vy,omega,fx,fy,torque\n\
                   2,2e-3,1,1.5e-3,2,3,4,0,0,0,0\n\
                   1,1e-3,1,1e-3,2,3,4,0,0,0,0\n\
                   1,1e-3,0,0,0,0,-1.25E+1,0,0,0,0\n";
        let p = parse_particles(csv).unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[&0][0].vy, -12.5);
        assert_eq!(p[&1][0].t, 1e-3);
        assert_eq!(p[&1][1].x, 1.5e-3);
    }

    #[test]
    fn header_only_is_an_error() {
        let e = parse_particles("step,time,id,x,y,vx,vy\n").unwrap_err();
        assert!(e.to_string().contains("no particle rows"), "{e}");
    }

    #[test]
    fn bad_number_names_line_and_column() {
        let e = parse_particles("time,id,x,y,vx,vy\n0,0,1,2,zz,4\n").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("line 2") && msg.contains("`vx`"), "{msg}");
    }

    #[test]
    fn ranges_of_constant_and_nonfinite_data() {
        assert_eq!(axis_range([0.0, 0.0].into_iter(), 0.05), Some((-1.0, 1.0)));
        assert_eq!(axis_range([f64::NAN].into_iter(), 0.05), None);
        let (lo, hi) = axis_range([1.0, f64::INFINITY, 3.0].into_iter(), 0.0).unwrap();
        assert_eq!((lo, hi), (1.0, 3.0));
    }

    #[test]
    fn tick_labels() {
        assert_eq!(tick_label(-1e-17, 1.2), "0");
        assert_eq!(tick_label(0.25, 1.0), "0.25");
        assert_eq!(tick_label(1.5e-6, 1e-5), "1.5e-6");
    }

    #[test]
    fn ids_accept_integral_floats_only() {
        assert_eq!(parse_id("7"), Some(7));
        assert_eq!(parse_id("7.0"), Some(7));
        assert_eq!(parse_id("7.5"), None);
        assert_eq!(parse_id("-1"), None);
    }
}
