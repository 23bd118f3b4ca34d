//! The throat map of a rockfill run (`rockflow plot` when `channels.csv` lies beside the
//! particles file): every throat of `channels.csv` drawn as its segment of closest approach,
//! coloured by its mean total flux q_total (viridis, 0 dark … largest yellow), the jammed
//! throats (no net aggregate flux over the run, q_s ≤ 0) in red with a cross at the middle.
//! The map an engineer looks at first: where the mortar and the aggregates go, and where
//! they do not.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use plotters::prelude::*;

use crate::plot::{encode_png, ensure_font, FONT_FAMILY, HEIGHT, WIDTH};

/// Jammed throats.
const JAMMED: RGBColor = RGBColor(220, 20, 30);

/// One throat row of `channels.csv` (lattice units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThroatRow {
    pub p0: [f64; 2],
    pub p1: [f64; 2],
    pub q_s: f64,
    pub q_total: f64,
}

impl ThroatRow {
    /// No net aggregate flux through the throat over the run.
    pub fn jammed(&self) -> bool {
        self.q_s <= 0.0
    }
}

/// Parses `channels.csv` (`id,between,x0,y0,x1,y1,width,ar,q_f,q_s,q_total,role`; the
/// `between` column may hold no comma).
pub fn parse_channels(text: &str) -> anyhow::Result<Vec<ThroatRow>> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines
        .next()
        .context("the file is empty")?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h.trim() == name)
            .with_context(|| format!("missing column `{name}`"))
    };
    let c = [
        col("x0")?,
        col("y0")?,
        col("x1")?,
        col("y1")?,
        col("q_s")?,
        col("q_total")?,
    ];
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            bail!(
                "row {}: {} fields, the header has {}",
                k + 1,
                f.len(),
                header.len()
            );
        }
        let num = |i: usize| -> anyhow::Result<f64> {
            f[c[i]]
                .trim()
                .parse()
                .with_context(|| format!("row {}: `{}` is not a number", k + 1, f[c[i]]))
        };
        rows.push(ThroatRow {
            p0: [num(0)?, num(1)?],
            p1: [num(2)?, num(3)?],
            q_s: num(4)?,
            q_total: num(5)?,
        });
    }
    Ok(rows)
}

/// The grid size (nx, ny) from the `WholeExtent` of a run's `fields/final.vti` (its header
/// only is read).
pub fn grid_of_run(run_dir: &Path) -> Option<(f64, f64)> {
    use std::io::Read;
    let mut head = vec![0u8; 4096];
    let mut f = std::fs::File::open(run_dir.join("fields").join("final.vti")).ok()?;
    let n = f.read(&mut head).ok()?;
    let text = String::from_utf8_lossy(&head[..n]);
    let ext = text.split("WholeExtent=\"").nth(1)?.split('"').next()?;
    let v: Vec<f64> = ext
        .split_whitespace()
        .filter_map(|s| s.parse().ok())
        .collect();
    (v.len() == 6).then(|| (v[1] - v[0], v[3] - v[2]))
}

/// Draws `channels` (a run's `channels.csv`) into `out_dir/throats.png` over a domain of
/// `grid` cells (None: the throats' extent). Returns the path.
pub fn plot_throats(
    channels: &Path,
    out_dir: &Path,
    grid: Option<(f64, f64)>,
) -> anyhow::Result<PathBuf> {
    let rows = crate::plot::read_input(channels, "channels", parse_channels)?;
    crate::output::out_dir::check(out_dir)?;
    ensure_font()?;
    let (nx, ny) = grid.unwrap_or_else(|| {
        rows.iter().fold((1.0f64, 1.0f64), |(a, b), r| {
            (a.max(r.p0[0]).max(r.p1[0]), b.max(r.p0[1]).max(r.p1[1]))
        })
    });
    let q_max = rows.iter().map(|r| r.q_total).fold(0.0f64, f64::max);
    let jammed = rows.iter().filter(|r| r.jammed()).count();
    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        // Equal scales on x and y: pad the shorter range to the plotting area's aspect.
        let aspect = (WIDTH as f64 - 120.0) / (HEIGHT as f64 - 150.0);
        let (w, h) = if nx / ny > aspect {
            (nx, nx / aspect)
        } else {
            (ny * aspect, ny)
        };
        let (x0, y0) = (0.5 * (nx - w), 0.5 * (ny - h));
        let caption = format!(
            "Throats: colour = mean flux q_total, 0 … {q_max:.3e} (lattice area/step); red ×: jammed ({jammed} of {}, q_s ≤ 0)",
            rows.len()
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, (FONT_FAMILY, 18))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x0 + w, y0..y0 + h)?;
        chart
            .configure_mesh()
            .x_desc("x (cells)")
            .y_desc("y (cells)")
            .axis_desc_style((FONT_FAMILY, 18))
            .label_style((FONT_FAMILY, 14))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()?;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (nx, ny)],
            RGBColor(120, 120, 120).stroke_width(1),
        )))?;
        for r in &rows {
            let t = if q_max > 0.0 {
                (r.q_total / q_max).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = colorous::VIRIDIS.eval_continuous(t);
            let (colour, width) = if r.jammed() {
                (JAMMED, 2)
            } else {
                (RGBColor(c.r, c.g, c.b), 4)
            };
            let seg = vec![(r.p0[0], r.p0[1]), (r.p1[0], r.p1[1])];
            chart.draw_series(LineSeries::new(seg, colour.stroke_width(width)))?;
            if r.jammed() {
                let m = (0.5 * (r.p0[0] + r.p1[0]), 0.5 * (r.p0[1] + r.p1[1]));
                chart.draw_series(std::iter::once(Cross::new(m, 5, JAMMED.stroke_width(2))))?;
            }
        }
        root.present()?;
    }
    let path = out_dir.join("throats.png");
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    crate::output::atomic::write_atomic(&path, &encode_png(buf)?)?;
    Ok(path)
}
