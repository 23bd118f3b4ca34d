//! The paper's Figs 10–13 from a sweep's results.csv: PF vs Ar by Gn, PF vs Ar by φ_s, the
//! components PF, PF_s and PF_f vs Ar, and φ_s^p vs Ar; Figs 10–12 also against the hydraulic
//! reference (PF_rel = PF/PF_hyd; φ_s^p is the same in both readings). Points are joined by
//! lines. Error bars: where a point has two or more runs (replicas), the Student-t 95 %
//! interval of their mean ([`super::stats::mean_ci95`]); with one run, ± the window-to-window
//! standard deviation of results.csv (`pf_window_std`, …). φ_s^p has no window std, so a
//! single run has no bar.
//!
//! Drawing follows `crate::plot`: plotters into an RGB buffer, PNG-encoded with `image`,
//! written atomically, text in the bundled DejaVu Sans (no system fonts). Rows that failed are
//! left out; rows that share (series, Ar) — replicas, or a further swept axis such as the
//! seed — are averaged.

use super::results::{ResultRow, ResultsTable};
use crate::passing::PassingResult;
use anyhow::Context;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

pub use crate::plot::{HEIGHT, WIDTH};

use crate::plot::FONT_FAMILY;

/// The plot files, in the order they are made.
pub const PLOT_FILES: [&str; 7] = [
    "pf_vs_ar_by_gn.png",
    "pf_vs_ar_by_phi.png",
    "pf_components_vs_ar.png",
    "phi_passed_vs_ar.png",
    "pf_rel_vs_ar_by_gn.png",
    "pf_rel_vs_ar_by_phi.png",
    "pf_rel_components_vs_ar.png",
];

/// What [`make_plots`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlotReport {
    pub written: Vec<PathBuf>,
    /// Why a plot was skipped or what it shows when an axis is missing.
    pub notes: Vec<String>,
}

/// One point with its error bar (half-height).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Point {
    x: f64,
    y: f64,
    err: f64,
}

struct Series {
    label: String,
    points: Vec<Point>,
}

use crate::plot::ensure_font;

/// Sorted distinct values of the axis `key` among `rows`; empty when no row has it.
fn distinct(rows: &[&ResultRow], key: &str) -> Vec<f64> {
    let mut v: Vec<f64> = rows.iter().filter_map(|r| r.axis_f64(key)).collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

/// The middle of sorted values (the lower middle of an even count).
fn middle(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v[(v.len() - 1) / 2])
}

/// Rows at `key = value` (all rows when `value` is `None`, i.e. the axis is absent).
fn at<'a>(rows: &[&'a ResultRow], key: &str, value: Option<f64>) -> Vec<&'a ResultRow> {
    rows.iter()
        .copied()
        .filter(|r| value.is_none() || r.axis_f64(key) == value)
        .collect()
}

/// Points (Ar, y ± err) of `rows`, averaged per Ar, sorted by Ar: with two or more rows at an
/// Ar the bar is their Student-t 95 % half-width, with one its window std.
fn points(rows: &[&ResultRow], y: fn(&PassingResult) -> (f64, f64)) -> Vec<Point> {
    let mut acc: Vec<(f64, Vec<f64>, f64)> = Vec::new();
    for r in rows {
        let (Some(x), Some(p)) = (r.axis_f64("ar"), r.passing.as_ref()) else {
            continue;
        };
        let (v, e) = y(p);
        if !v.is_finite() {
            continue;
        }
        let e = if e.is_finite() { e } else { 0.0 };
        match acc.iter_mut().find(|a| a.0 == x) {
            Some(a) => a.1.push(v),
            None => acc.push((x, vec![v], e)),
        }
    }
    let mut pts: Vec<Point> = acc
        .into_iter()
        .filter_map(|(x, v, e)| {
            let (mean, half) = super::stats::mean_ci95(&v)?;
            Some(Point {
                x,
                y: mean,
                err: half.filter(|h| h.is_finite()).unwrap_or(e),
            })
        })
        .collect();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x));
    pts
}

/// One series per value of `key` (or one series "all cases" when the axis is absent).
fn series_by(
    rows: &[&ResultRow],
    key: &str,
    label: &str,
    y: fn(&PassingResult) -> (f64, f64),
) -> Vec<Series> {
    let values = distinct(rows, key);
    if values.is_empty() {
        return vec![Series {
            label: "all cases".into(),
            points: points(rows, y),
        }];
    }
    values
        .into_iter()
        .map(|v| Series {
            label: format!("{label} = {}", fmt_num(v)),
            points: points(&at(rows, key, Some(v)), y),
        })
        .collect()
}

fn fmt_num(v: f64) -> String {
    format!("{v}")
}

/// `", φs = 0.46"` or `""` when the axis is absent.
fn fixed_note(label: &str, value: Option<f64>) -> String {
    value.map_or(String::new(), |v| format!(", {label} = {}", fmt_num(v)))
}

/// Writes the plots of [`PLOT_FILES`] into `out_dir` from `table`. A plot that cannot be
/// made (no Ar axis, a single Ar value, no successful case) is skipped with a note; a missing
/// φ_s or Gn axis gives a plot of all cases with a note.
pub fn make_plots(table: &ResultsTable, out_dir: &Path) -> anyhow::Result<PlotReport> {
    let mut report = PlotReport::default();
    let ok: Vec<&ResultRow> = table.rows.iter().filter(|r| r.ok()).collect();
    let Some(sl) = slices(ok, &mut report.notes) else {
        return Ok(report);
    };
    ensure_font()?;
    write_plots(figures(&sl), out_dir, &mut report)?;
    Ok(report)
}

/// The successful rows and the slices of them the figures show.
struct Slices<'a> {
    ok: Vec<&'a ResultRow>,
    phi_max: Option<f64>,
    gn_max: Option<f64>,
    phi_mid: Option<f64>,
    gn_mid: Option<f64>,
    /// The rows at the middle φ_s and Gn.
    mid: Vec<&'a ResultRow>,
}

/// The slices of the successful rows `ok`; `None` (with a note) when there is nothing to plot
/// against Ar. A missing φ_s or Gn axis is noted.
fn slices<'a>(ok: Vec<&'a ResultRow>, notes: &mut Vec<String>) -> Option<Slices<'a>> {
    if ok.is_empty() {
        notes.push("no plots: no case finished successfully".into());
        return None;
    }
    let ars = distinct(&ok, "ar");
    if ars.len() < 2 {
        notes.push(format!(
            "no plots: they are against Ar, and the results have {} (an `ar` or `scene.ar` axis with at least two values is needed)",
            if ars.is_empty() { "no Ar column".to_string() } else { format!("the single value Ar = {}", ars[0]) }
        ));
        return None;
    }
    let phis = distinct(&ok, "phi_s");
    let gns = distinct(&ok, "gn");
    for (name, vals) in [("phi_s", &phis), ("gn", &gns)] {
        if vals.is_empty() {
            notes.push(format!(
                "no `{name}` axis: the plots treat all cases as one {name} value"
            ));
        }
    }
    let (phi_mid, gn_mid) = (middle(&phis), middle(&gns));
    Some(Slices {
        mid: at(&at(&ok, "phi_s", phi_mid), "gn", gn_mid),
        ok,
        phi_max: phis.last().copied(),
        gn_max: gns.last().copied(),
        phi_mid,
        gn_mid,
    })
}

/// A plot to draw: file name, caption, y-axis description and its series.
type PlannedPlot = (&'static str, String, &'static str, Vec<Series>);

/// What a series plots of a case: (value, error bar half-width).
type Measure = fn(&PassingResult) -> (f64, f64);

/// PF with its window standard deviation.
const PF: Measure = |p| (p.pf, p.pf_window_std);

/// Against the hydraulic reference: divided by PF_hyd (a constant of the point's geometry);
/// NaN (left out) without one.
const PF_REL: Measure = |p| {
    (
        p.pf_rel.unwrap_or(f64::NAN),
        p.pf_window_std / p.pf_hyd.unwrap_or(f64::NAN),
    )
};

/// The paper's Figs 10–13, then Figs 10–12 against the hydraulic reference.
fn figures(sl: &Slices<'_>) -> Vec<PlannedPlot> {
    let y_rel = "PF_rel (PF over the fluid-only PF_hyd of the rocks)";
    let [fig10, fig11] =
        by_gn_and_by_phi(sl, 0, "Passing factor PF vs Ar", "passing factor PF", PF);
    let [rel10, rel11] = by_gn_and_by_phi(sl, 4, "PF_rel = PF/PF_hyd vs Ar", y_rel, PF_REL);
    let fig12 = components(
        sl,
        PLOT_FILES[2],
        ("PF, PF_s and PF_f vs Ar", "passing factor"),
        [
            ("PF", PF),
            ("PF_s (particles)", |p| (p.pf_s, p.pf_s_window_std)),
            ("PF_f (fluid)", |p| (p.pf_f, p.pf_f_window_std)),
        ],
    );
    let rel12 = components(
        sl,
        PLOT_FILES[6],
        ("PF_rel and its components vs Ar", "passing factor / PF_hyd"),
        [
            ("PF_rel", PF_REL),
            ("PF_s/PF_hyd (particles)", |p| {
                let h = p.pf_hyd.unwrap_or(f64::NAN);
                (p.pf_s / h, p.pf_s_window_std / h)
            }),
            ("PF_f/PF_hyd (fluid)", |p| {
                let h = p.pf_hyd.unwrap_or(f64::NAN);
                (p.pf_f / h, p.pf_f_window_std / h)
            }),
        ],
    );
    // Fig 13: φ_s^p vs Ar by φ_s at the middle Gn (no window std available).
    let fig13 = (
        PLOT_FILES[3],
        format!(
            "Passed solid fraction φs^p vs Ar{}",
            fixed_note("Gn", sl.gn_mid)
        ),
        "φs^p = Q_s/(Q_s + Q_f)",
        series_by(&at(&sl.ok, "gn", sl.gn_mid), "phi_s", "φs", |p| {
            (p.phi_s_passed, 0.0)
        }),
    );
    vec![fig10, fig11, fig12, fig13, rel10, rel11, rel12]
}

/// `y` against Ar as in Figs 10 and 11 (files `PLOT_FILES[first]` and the next): one series
/// per Gn at the largest φ_s, and one per φ_s at the largest Gn.
fn by_gn_and_by_phi(
    sl: &Slices<'_>,
    first: usize,
    title: &str,
    y_desc: &'static str,
    y: Measure,
) -> [PlannedPlot; 2] {
    [
        (
            PLOT_FILES[first],
            format!("{title}{}", fixed_note("φs", sl.phi_max)),
            y_desc,
            series_by(&at(&sl.ok, "phi_s", sl.phi_max), "gn", "Gn", y),
        ),
        (
            PLOT_FILES[first + 1],
            format!("{title}{}", fixed_note("Gn", sl.gn_max)),
            y_desc,
            series_by(&at(&sl.ok, "gn", sl.gn_max), "phi_s", "φs", y),
        ),
    ]
}

/// A PF and its components against Ar at the middle φ_s and Gn, as Fig 12: one series per
/// (label, y) of `parts`; `(title, y_desc)` caption it.
fn components(
    sl: &Slices<'_>,
    file: &'static str,
    (title, y_desc): (&str, &'static str),
    parts: [(&str, Measure); 3],
) -> PlannedPlot {
    (
        file,
        format!(
            "{title}{}{}",
            fixed_note("Gn", sl.gn_mid),
            fixed_note("φs", sl.phi_mid)
        ),
        y_desc,
        parts
            .iter()
            .map(|&(label, y)| Series {
                label: label.into(),
                points: points(&sl.mid, y),
            })
            .collect(),
    )
}

/// Draws each plot with a series into `out_dir`; an empty one is skipped with a note.
fn write_plots(
    plots: Vec<PlannedPlot>,
    out_dir: &Path,
    report: &mut PlotReport,
) -> anyhow::Result<()> {
    for (file, caption, y_desc, series) in plots {
        let series: Vec<Series> = series
            .into_iter()
            .filter(|s| !s.points.is_empty())
            .collect();
        if series.is_empty() {
            report
                .notes
                .push(format!("{file} skipped: no successful case in its slice"));
            continue;
        }
        let png = render(&caption, "Ar = d_gap / d_particle", y_desc, &series)
            .with_context(|| format!("drawing {file}"))?;
        let path = out_dir.join(file);
        crate::output::atomic::write_atomic(&path, &png)?;
        report.written.push(path);
    }
    Ok(())
}

/// Draws one chart and returns it PNG-encoded.
fn render(caption: &str, x_desc: &str, y_desc: &str, series: &[Series]) -> anyhow::Result<Vec<u8>> {
    let all = || series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.x), b.max(p.x))
    });
    let pad = if x1 > x0 { 0.05 * (x1 - x0) } else { 0.5 };
    x0 -= pad;
    x1 += pad;
    let y_lo = all().map(|p| p.y - p.err).fold(0.0_f64, f64::min);
    let y_hi = all().map(|p| p.y + p.err).fold(f64::NEG_INFINITY, f64::max);
    let y_hi = if y_hi > y_lo {
        y_hi + 0.08 * (y_hi - y_lo)
    } else {
        y_lo + 1.0
    };
    let cap = 0.006 * (x1 - x0);

    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, (FONT_FAMILY, 28))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(x0..x1, y_lo..y_hi)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .axis_desc_style((FONT_FAMILY, 22))
            .label_style((FONT_FAMILY, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (k, s) in series.iter().enumerate() {
            let [r, g, b] = crate::plot::series_color(k);
            let colour = RGBColor(r, g, b);
            let line: Vec<(f64, f64)> = s.points.iter().map(|p| (p.x, p.y)).collect();
            chart
                .draw_series(LineSeries::new(line, colour.stroke_width(2)))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                });
            chart.draw_series(
                s.points
                    .iter()
                    .map(|p| Circle::new((p.x, p.y), 5, colour.filled())),
            )?;
            for p in s.points.iter().filter(|p| p.err > 0.0) {
                let (lo, hi) = (p.y - p.err, p.y + p.err);
                let style = colour.stroke_width(2);
                chart.draw_series([
                    PathElement::new(vec![(p.x, lo), (p.x, hi)], style),
                    PathElement::new(vec![(p.x - cap, lo), (p.x + cap, lo)], style),
                    PathElement::new(vec![(p.x - cap, hi), (p.x + cap, hi)], style),
                ])?;
            }
        }
        chart
            .configure_series_labels()
            .label_font((FONT_FAMILY, 18))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
        root.present()?;
    }
    crate::plot::encode_png(buf)
}
