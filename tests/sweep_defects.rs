//! The sweep and plot defects a new user found (issue 23, item 4), through the release binary:
//! `sweep --merge` fails naming the cases it lacks, trailing ones too (it knows the sweep's
//! size from `sweep-plan.json`); a sweep refuses `run.steps` on a `[flux]` base as `run`
//! does (exit 2); `plot` exits 2 on a bad CSV and on an `--out` that is a file.

use std::path::Path;
use std::process::{Command, Output};

const BAD_INPUT: i32 = 2;

fn rockflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args(args)
        .output()
        .expect("the rockflow binary runs")
}

fn stderr_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A sweep file over the shipped single channel, shortened to 40 + 2 × 20 steps a run, with
/// `set` entries `extra` and the axis `ar = [1.5, 3.0]`.
fn write_sweep(dir: &Path, extra: &[&str]) -> String {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/single_channel.toml");
    let mut set = vec![
        "run.frames_every=0",
        "run.particles_every=0",
        "run.backend=\"cpu\"",
        "flux.warmup=40",
        "flux.window=20",
        "flux.windows=2",
        "flux.jam_windows=1",
    ];
    set.extend_from_slice(extra);
    let set: Vec<String> = set.iter().map(|s| format!("{s:?}")).collect();
    let spec = dir.join("sweep.toml");
    std::fs::write(
        &spec,
        format!(
            "base = {:?}\nset = [{}]\n\n[axes]\nar = [1.5, 3.0]\n",
            base.display().to_string(),
            set.join(", ")
        ),
    )
    .unwrap();
    spec.display().to_string()
}

#[test]
fn merge_of_an_unfinished_sweep_fails_naming_the_trailing_case() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write_sweep(dir.path(), &[]);
    let out = dir.path().join("out").display().to_string();
    // Shard 1 of 2 runs case 0 only; case 1, the last one, never ran.
    let o = rockflow(&["sweep", &spec, "--out", &out, "--shard", "1/2", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_of(&o));
    let m = rockflow(&["sweep", "--merge", &out]);
    let err = stderr_of(&m);
    assert_eq!(m.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no result for 1 of the sweep's 2 cases") && err.contains("1 ar=3.0"),
        "{err}"
    );
    // The second shard completes the sweep: the merge then succeeds.
    let o = rockflow(&["sweep", &spec, "--out", &out, "--shard", "2/2", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_of(&o));
    let m = rockflow(&["sweep", "--merge", &out]);
    assert_eq!(m.status.code(), Some(0), "{}", stderr_of(&m));
}

#[test]
fn sweep_refuses_run_steps_on_a_flux_base() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write_sweep(dir.path(), &["run.steps=100"]);
    let out = dir.path().join("out");
    let o = rockflow(&[
        "sweep",
        &spec,
        "--out",
        &out.display().to_string(),
        "--quiet",
    ]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(BAD_INPUT), "{err}");
    assert!(
        err.contains("`set run.steps` = 100") && err.contains("flux.windows"),
        "{err}"
    );
    assert!(!out.join("cases").exists(), "nothing ran");
}

#[test]
fn plot_of_a_bad_csv_or_into_a_file_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("particles.csv");
    std::fs::write(&csv, "step,time,id,x,y,vx,vy\n0,0.0,0,1.0,2.0,oops,0.0\n").unwrap();
    let csv_arg = csv.display().to_string();
    let o = rockflow(&["plot", &csv_arg]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(BAD_INPUT), "{err}");
    assert!(
        err.contains(&csv_arg) && err.contains("`oops` is not a number"),
        "{err}"
    );

    std::fs::write(&csv, "step,time,id,x,y,vx,vy\n0,0.0,0,1.0,2.0,0.0,0.0\n").unwrap();
    let file = dir.path().join("not-a-folder");
    std::fs::write(&file, "").unwrap();
    let o = rockflow(&["plot", &csv_arg, "--out", &file.display().to_string()]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(BAD_INPUT), "{err}");
    assert!(err.contains("is a regular file, not a folder"), "{err}");
}
