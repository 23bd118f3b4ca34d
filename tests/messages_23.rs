//! Issue 23 item 4, the messages that named the wrong thing: a rockfill too small for its
//! largest rock names the size that is short (`scene.height`, `scene.width`, `scene.min_gap`),
//! not `scene.grading` whatever is at fault; and a polygon's own errors (the library's, used
//! where a scene is built without `check`) name its closing edge n−1–0 and call a closed
//! ring, a repeated point and collinear points what they are, not a self-intersection.

use rockflow::scene::polygon::{Polygon, PolygonError};
use std::path::Path;
use std::process::Command;

fn shipped(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name)
}

/// `check` of a shipped case with one `--set`: exits 2 naming `field` (and not `wrong`).
fn blames(case: &str, set: &str, field: &str, wrong: &str) {
    let o = Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .arg("check")
        .arg(shipped(case))
        .args(["--set", set])
        .output()
        .expect("the rockflow binary runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{set}: {err}");
    assert!(
        err.contains(&format!("`{field}`")),
        "{set}: not {field}: {err}"
    );
    assert!(
        !err.contains(&format!("`{wrong}`")),
        "{set}: blames {wrong}: {err}"
    );
}

#[test]
fn a_scene_too_small_for_its_rocks_names_the_size_that_is_short() {
    // rockfill_large: rocks up to d = 120 cells, wall gaps min_gap·d = 6 cells each side.
    blames(
        "rockfill_large.toml",
        "scene.width=100",
        "scene.width",
        "scene.grading",
    );
    blames(
        "rockfill_large.toml",
        "scene.height=100",
        "scene.height",
        "scene.grading",
    );
    // The rock fits across 1600 cells alone; gaps of 1 × 1000 cells each side do not.
    blames(
        "rockfill_large.toml",
        "scene.particle_diameter=1000",
        "scene.min_gap",
        "scene.grading",
    );
}

#[test]
fn polygon_errors_say_what_is_wrong() {
    let err = |pts: &[[f64; 2]]| Polygon::new(pts.to_vec()).unwrap_err();
    // A bow tie of 4 points: the closing edge 3 runs from point 3 back to point 0.
    let bow = err(&[[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]]);
    let text = bow.to_string();
    assert!(text.contains("edge 3 (points 3–0)"), "{text}");
    assert!(!text.contains("3–4"), "{text}");
    let ring = err(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 0.0]]);
    assert_eq!(ring, PolygonError::ClosedRing { last: 3 });
    assert!(
        ring.to_string().contains("point 3 repeats point 0"),
        "{ring}"
    );
    let repeated = err(&[[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [0.0, 2.0]]);
    assert_eq!(repeated, PolygonError::Repeated(1));
    assert!(repeated.to_string().contains("points 1 and 2 coincide"));
    let line = err(&[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [2.0, 0.0]]);
    assert_eq!(line, PolygonError::Collinear);
    for e in [ring, repeated, line] {
        assert!(!e.to_string().contains("intersect"), "{e}");
    }
}
