//! `rockflow::plot::plot_particles` on a synthetic particles.csv: two particles over 50 output
//! steps with known trajectories (one settling with constant acceleration, one oscillating
//! sideways), written in the `{:e}` notation the simulator uses. The four charts must exist,
//! decode as PNGs of the documented size, and actually show something: more than one colour, and
//! pixels in each of the two series' colours. A second run over existing charts rewrites every
//! one of them with the new data. Bad inputs (missing file, missing column, no rows) must fail
//! with an error that names the file.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::Path;

use rockflow::plot::{plot_particles, series_color, HEIGHT, WIDTH};

const HEADER: &str = "step,time,id,x,y,vx,vy,omega,fx,fy,torque";

/// Two particles, ids 3 and 8, 50 steps of dt = 1e-3.
fn synthetic_csv() -> String {
    synthetic_csv_of(50)
}

/// The same trajectories over `steps` output steps.
fn synthetic_csv_of(steps: u32) -> String {
    let mut s = format!("{HEADER}\n");
    for step in 0..steps {
        let t = f64::from(step) * 1e-3;
        // Particle 3 settles from y = 0.05 with a = -9.81 and drifts slowly in x.
        let (x3, y3, vx3, vy3) = (0.02 + 0.01 * t, 0.05 - 0.5 * 9.81 * t * t, 0.01, -9.81 * t);
        // Particle 8 oscillates in x around 0.06, at rest in y.
        let w = 2.0 * std::f64::consts::PI / 0.05;
        let (x8, y8, vx8, vy8) = (
            0.06 + 0.005 * (w * t).sin(),
            0.04,
            0.005 * w * (w * t).cos(),
            0.0,
        );
        for (id, x, y, vx, vy) in [(3, x3, y3, vx3, vy3), (8, x8, y8, vx8, vy8)] {
            writeln!(
                s,
                "{step},{t:e},{id},{x:e},{y:e},{vx:e},{vy:e},0e0,0e0,0e0,0e0"
            )
            .unwrap();
        }
    }
    s
}

fn count_colour(img: &image::RgbImage, rgb: [u8; 3]) -> usize {
    img.pixels().filter(|p| p.0 == rgb).count()
}

#[test]
fn writes_four_nonblank_charts() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("particles.csv");
    std::fs::write(&csv, synthetic_csv()).unwrap();
    let out = dir.path().join("plots");

    let written = plot_particles(&csv, &out).unwrap();
    let names: Vec<_> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_str().unwrap().to_owned())
        .collect();
    assert_eq!(names, ["x_t.png", "y_t.png", "vx_t.png", "vy_t.png"]);

    for path in &written {
        assert_eq!(path.parent(), Some(out.as_path()));
        assert!(path.is_file(), "{} missing", path.display());
        let img = image::open(path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .to_rgb8();
        assert_eq!(img.dimensions(), (WIDTH, HEIGHT), "{}", path.display());

        let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(colours.len() > 1, "{} is blank", path.display());
        // Each series' line (and its legend swatch) is drawn in its palette colour.
        for index in 0..2 {
            let n = count_colour(&img, series_color(index));
            assert!(
                n > 100,
                "{}: only {n} pixels of series {index}'s colour",
                path.display()
            );
        }
        // Text (caption, tick labels, legend) is rendered: dark pixels that are neither series.
        let black = count_colour(&img, [0, 0, 0]);
        assert!(
            black > 1000,
            "{}: only {black} black pixels",
            path.display()
        );
    }
    // No stray temporary files from the atomic writes.
    let mut entries: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    entries.sort();
    assert_eq!(entries, ["vx_t.png", "vy_t.png", "x_t.png", "y_t.png"]);
}

/// Every chart of a second run replaces the file already there. Each old file is first
/// overwritten with a sentinel that is not a PNG; after the run, every chart must be a valid
/// PNG, byte-identical to the same data drawn into an empty folder (the new data: 30 steps
/// instead of 50, so every chart's time axis differs from the first run's).
#[test]
fn second_run_overwrites() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("plots");
    let old_csv = dir.path().join("old.csv");
    std::fs::write(&old_csv, synthetic_csv()).unwrap();
    let new_csv = dir.path().join("new.csv");
    std::fs::write(&new_csv, synthetic_csv_of(30)).unwrap();

    let first = plot_particles(&old_csv, &out).unwrap();
    let old_bytes: Vec<Vec<u8>> = first.iter().map(|p| std::fs::read(p).unwrap()).collect();
    // The new data drawn into a fresh folder: what each rewritten chart must be.
    let fresh = plot_particles(&new_csv, &dir.path().join("fresh")).unwrap();
    let new_bytes: Vec<Vec<u8>> = fresh.iter().map(|p| std::fs::read(p).unwrap()).collect();
    const SENTINEL: &[u8] = b"stale chart, not a PNG";
    for (path, (old, new)) in first.iter().zip(old_bytes.iter().zip(&new_bytes)) {
        assert_ne!(
            old,
            new,
            "{}: old and new data draw the same chart",
            path.display()
        );
        std::fs::write(path, SENTINEL).unwrap();
    }

    let second = plot_particles(&new_csv, &out).unwrap();
    assert_eq!(first, second, "the same paths, in the same order");
    for (path, new) in second.iter().zip(&new_bytes) {
        let bytes = std::fs::read(path).unwrap();
        assert_ne!(bytes, SENTINEL, "{} was not rewritten", path.display());
        let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
            .unwrap_or_else(|e| panic!("{}: not a PNG after the rerun: {e}", path.display()))
            .to_rgb8();
        assert_eq!(img.dimensions(), (WIDTH, HEIGHT), "{}", path.display());
        assert!(
            &bytes == new,
            "{}: the rewritten chart is not the new data's",
            path.display()
        );
    }
    let mut entries: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    entries.sort();
    assert_eq!(entries, ["vx_t.png", "vy_t.png", "x_t.png", "y_t.png"]);
}

fn error_of(csv: &Path) -> String {
    let out = csv.parent().unwrap().join("plots");
    let e = plot_particles(csv, &out).expect_err("must fail");
    assert!(!out.join("x_t.png").exists(), "no chart on error");
    format!("{e:#}")
}

#[test]
fn missing_column_is_an_error_naming_file_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("particles.csv");
    // The vy column is absent.
    let text: String = synthetic_csv()
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(6);
            f.join(",") + "\n"
        })
        .collect();
    std::fs::write(&csv, text).unwrap();
    let msg = error_of(&csv);
    assert!(msg.contains(&csv.display().to_string()), "{msg}");
    assert!(msg.contains("missing column `vy`"), "{msg}");
}

#[test]
fn missing_file_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("nope.csv");
    let msg = error_of(&csv);
    assert!(msg.contains(&csv.display().to_string()), "{msg}");
}

#[test]
fn header_without_rows_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("particles.csv");
    std::fs::write(&csv, format!("{HEADER}\n")).unwrap();
    let msg = error_of(&csv);
    assert!(msg.contains(&csv.display().to_string()), "{msg}");
    assert!(msg.contains("no particle rows"), "{msg}");
}

#[test]
fn throat_map_marks_jammed_throats_in_red() {
    // Three throats; the one with q_s = 0 (no aggregate passed) is drawn red (220, 20, 30),
    // the others by their flux on viridis, which never reaches that red.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("channels.csv");
    let rows = |q_s_last: &str| {
        format!(
            "id,between,x0,y0,x1,y1,width,ar,q_f,q_s,q_total,role\n\
             0,rock 0 – rock 1,10,50,30,50,20,2.5,0.1,0.02,0.12,main\n\
             1,rock 1 – right wall,60,50,80,50,20,2.5,0.05,0.01,0.06,tributary\n\
             2,left wall – rock 0,0,20,12,20,12,1.5,0.001,{q_s_last},0.001,tributary\n"
        )
    };
    let red = |path: &std::path::Path| {
        image::open(path)
            .unwrap()
            .to_rgb8()
            .pixels()
            .filter(|p| p.0 == [220, 20, 30])
            .count()
    };
    std::fs::write(&csv, rows("0")).unwrap();
    let out = rockflow::plot_throats::plot_throats(&csv, dir.path(), Some((80.0, 100.0))).unwrap();
    let img = image::open(&out).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (1024, 768));
    assert!(red(&out) > 20, "the jammed throat is drawn");
    std::fs::write(&csv, rows("0.0001")).unwrap();
    let out = rockflow::plot_throats::plot_throats(&csv, dir.path(), Some((80.0, 100.0))).unwrap();
    assert_eq!(red(&out), 0, "no throat jammed, no red");
    std::fs::write(&csv, "id,x0\n1,2\n").unwrap();
    let e = rockflow::plot_throats::plot_throats(&csv, dir.path(), None).unwrap_err();
    assert!(format!("{e:#}").contains("missing column `y0`"), "{e:#}");
}
