//! `summary.json`'s `time_split` (docs/outputs.md): the seconds of the coupled step's parts,
//! [fluid, coverage, dem]. Found missing by the mutation sample of 2026-12-22
//! (docs/testing.md): `TimeSplit::record` replaced by `()` left every part at 0 unnoticed.

mod common;
use common::*;
use rockflow::case::BackendChoice;

#[test]
fn time_split_books_each_part_of_the_coupled_step() {
    // A disc settling in a walled box: every coupled step runs the fluid, moves the covered
    // cells and steps the DEM, so each part took time, and together they are part of the
    // stepping time `step_seconds` (which also holds the guard and the outputs), never more.
    let text = "[domain]\nnx = 40\nny = 60\n[boundary]\nx = \"wall\"\ny = \"wall\"\n\
                [dem]\ngravity = [0.0, -1e-4]\n[run]\nsteps = 400\n\
                [[particles]]\nx = 20.0\ny = 40.0\nradius = 5.0\ndensity = 2.0\n";
    let (s, _dir) = run_in_folder(text, BackendChoice::Cpu);
    let [fluid, coverage, dem] = s.time_split.expect("a run with discs reports its split");
    let parts = fluid + coverage + dem;
    eprintln!(
        "fluid {fluid:.3e} s, coverage {coverage:.3e} s, dem {dem:.3e} s; stepping {:.3e} s",
        s.step_seconds
    );
    assert!(
        fluid > 0.0 && coverage > 0.0 && dem > 0.0,
        "{:?}",
        s.time_split
    );
    assert!(
        parts <= s.step_seconds,
        "parts {parts:e} s > stepping {:e} s",
        s.step_seconds
    );
    // The fluid step of 2 400 cells is most of a coupled step of one disc. Measured (CPU):
    // fluid 6.8e-2 s, coverage 6.6e-3 s, dem 2.6e-4 s of a stepping time of 8.0e-2 s.
    assert!(fluid > dem && fluid > coverage, "{:?}", s.time_split);
}
