//! The defects a new user found (issue 23, item 4), through the release binary: an unstable
//! reference of a `[flux]` study ends it with exit 3 and a top-level summary.json "unstable";
//! fixed discs that leave no fluid cell, a disc wider than its channel and an initial spin
//! whose rim outruns the Mach limit are refused (exit 2, naming the field); polygon and enum
//! messages name the right thing once; a capped Herschel–Bulkley law too thin to run blames
//! the cap; keys the chosen model does not use, and a single channel whose gap leaves no room
//! for its rocks, are warned about.

mod common;

use std::path::Path;
use std::process::{Command, Output};

fn rockflow(args: &[&str], case: &Path, sets: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rockflow"));
    c.arg(args[0]).arg(case).args(&args[1..]);
    for s in sets {
        c.args(["--set", s]);
    }
    c.output().expect("the rockflow binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn shipped(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name)
}

/// `check` of `case` with `sets` exits 2 and its message holds every fragment and none of
/// `absent`.
fn refused(case: &Path, sets: &[&str], fragments: &[&str], absent: &[&str]) {
    let o = rockflow(&["check"], case, sets);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{sets:?}: {err}");
    for f in fragments {
        assert!(err.contains(f), "{sets:?}: lacks {f:?}: {err}");
    }
    for f in absent {
        assert!(!err.contains(f), "{sets:?}: says {f:?}: {err}");
    }
}

#[test]
fn an_unstable_reference_ends_the_study_unstable_with_a_summary() {
    let d = tempfile::tempdir().unwrap();
    let case = d.path().join("case.toml");
    std::fs::write(&case, common::RESUME_CASE).unwrap();
    let out = d.path().join("out");
    // Mach 0.02: the no-rock reference, the fastest flow, passes it within ~150 steps.
    let o = Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .arg("run")
        .arg(&case)
        .args(["--quiet", "--set", "run.max_mach=0.02", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "unstable", "{summary}");
    let message = summary["message"].as_str().unwrap();
    assert!(message.contains("reference run went unstable"), "{message}");
    assert!(summary["unstable_step"].as_u64().is_some(), "{summary}");
}

#[test]
fn geometry_that_leaves_no_room_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let base = "[domain]\nnx = 20\nny = 20\n[boundary]\nx = \"wall\"\ny = \"wall\"\n[fluid]\nviscosity = 0.1\n";
    // A fixed disc of radius 15 centred in a 20 × 20 box covers every cell.
    let rock = d.path().join("rock.toml");
    std::fs::write(
        &rock,
        format!("{base}[[particles]]\nx = 10.0\ny = 10.0\nradius = 15.0\nfixed = true\n"),
    )
    .unwrap();
    refused(&rock, &[], &["`particles`", "no fluid is left"], &[]);
    // Radius 13 leaves the corners (distance 14.1 from the centre): accepted.
    let o = rockflow(&["check"], &rock, &["particles.0.radius=13.0"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));

    // A moving disc wider than the 48-cell channel: named as such, no "allowed [30, 18]".
    let settling = shipped("settling_bingham.toml");
    refused(
        &settling,
        &["particles.0.radius=30"],
        &["particles[0].radius", "wider than the domain", "at most 24"],
        &["[30, 18]"],
    );
    // A spin whose rim speed |ω|·R = 0.6 exceeds max_mach · c_s = 0.289.
    refused(
        &settling,
        &["particles.0.omega=0.1"],
        &["particles[0].omega", "rim speed", "4.811252e-2"],
        &[],
    );
}

#[test]
fn messages_name_the_right_field_once() {
    let d = tempfile::tempdir().unwrap();
    let base = "[domain]\nnx = 40\nny = 40\n[boundary]\nx = \"wall\"\ny = \"periodic\"\n[fluid]\nviscosity = 0.1\n";
    let poly = |points: &str| {
        let p = d.path().join("poly.toml");
        std::fs::write(
            &p,
            format!("{base}[[obstacles]]\nshape = \"polygon\"\npoints = {points}\n"),
        )
        .unwrap();
        p
    };
    let two = poly("[[5.0, 5.0], [9.0, 5.0]]");
    refused(
        &two,
        &[],
        &["2 points", "at least 3 points"],
        &["2 points: 2 points"],
    );
    // A bow tie: its closing edge 3 (points 3–0) crosses edge 1.
    let bow = poly("[[5.0, 5.0], [15.0, 5.0], [5.0, 15.0], [15.0, 15.0]]");
    refused(&bow, &[], &["points 3–0"], &["points 3–4"]);
    let ring = poly("[[5.0, 5.0], [15.0, 5.0], [15.0, 15.0], [5.0, 5.0]]");
    refused(&ring, &[], &["point 3 repeats point 0"], &["intersect"]);
    let line = poly("[[5.0, 5.0], [10.0, 5.0], [15.0, 5.0]]");
    refused(&line, &[], &["on one line"], &["intersect"]);
    let repeated = poly("[[5.0, 5.0], [15.0, 5.0], [15.0, 5.0], [5.0, 15.0]]");
    refused(&repeated, &[], &["points 1 and 2 coincide"], &["intersect"]);

    let tg = shipped("taylor_green.toml");
    refused(
        &tg,
        &["scene.kind=\"nonsense\""],
        &["one of `none`"],
        &["one of one of"],
    );

    // Herschel–Bulkley capped at ν = 5e-4 lattice (τ = 0.5015): the cap, not the consistency,
    // sets the least viscosity, so only raising the cap helps.
    let hb = shipped("poiseuille_herschel_bulkley.toml");
    refused(
        &hb,
        &["fluid.max_viscosity=5e-4"],
        &["fluid.max_viscosity", "raise fluid.max_viscosity"],
        &["raise the consistency"],
    );
}

#[test]
fn keys_the_model_does_not_use_are_warned_about() {
    let warned = |case: &Path, sets: &[&str], fragment: &str| {
        let o = rockflow(&["check"], case, sets);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("warning: {fragment}")),
            "{sets:?}: no warning {fragment:?}: {}",
            stderr(&o)
        );
    };
    let tg = shipped("taylor_green.toml");
    warned(
        &tg,
        &["fluid.regularization=1e6"],
        "fluid.regularization = 1000000 is unused",
    );
    warned(
        &shipped("poiseuille_newtonian.toml"),
        &["initial.amplitude=0.01"],
        "initial.amplitude = 0.01 is unused",
    );
    warned(&tg, &["scene.ar=2.0"], "the [scene] keys are unused");
    // The single channel's gap ar·d = width: no rocks fit, the channel is open.
    let channel = shipped("single_channel.toml");
    warned(
        &channel,
        &["scene.ar=10"],
        "scene.ar = 10: the gap ar·d = 80",
    );
    let o = rockflow(&["check"], &channel, &["scene.ar=9"]);
    assert!(!stderr(&o).contains("no rocks fit"), "{}", stderr(&o));
    // The shipped cases themselves raise none of these.
    let o = rockflow(&["check"], &tg, &[]);
    assert!(!stderr(&o).contains("unused"), "{}", stderr(&o));
}
