//! Drafting–kissing–tumbling (paper §3.1, shipped `cases/dkt_newtonian.toml` exactly): the
//! upper disc drafts in the lower one's wake (it falls faster at 1 s), the gap closes to
//! contact ("kissing", centre distance within 5 % of 2R) inside the paper's kissing phase,
//! 1.0–2.5 s, then the pair tumbles so the initially upper disc passes below the other inside
//! the paper's tumbling phase, 2.5–3.5 s; sampled every fluid step, the discs never overlap
//! by more than a bound tied to the measured overlap.

mod common;
use common::*;

#[test]
fn drafting_kissing_tumbling_sequence() {
    let c = shipped("dkt_newtonian.toml", &[]);
    let (scene, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
    let u = scene.derived.units;
    let ly = c.domain.ny as f64;
    let r = scene.particles[0].radius;
    let gap0 = scene.particles[0].pos[1] - scene.particles[1].pos[1] - 2.0 * r;
    let mut kiss_time = None;
    let mut min_distance = f64::INFINITY;
    let mut tumbled_at = None;
    let mut contact_steps = 0;
    let mut drafting = None;
    let steps = (3.5 / u.dt) as u64;
    // One step at a time: a contact lasts about 13 fluid steps (the case's comment), so the
    // overlap is read at every step of it. Reading the particle rows costs nothing next to
    // the fluid step, so the run costs what advance(steps) would.
    for k in 1..=steps {
        s.advance(1).unwrap();
        let p = s.particle_rows();
        let dx = p[1].pos[0] - p[0].pos[0];
        let mut dy = p[1].pos[1] - p[0].pos[1];
        dy -= ly * (dy / ly).round();
        let dist = dx.hypot(dy);
        let t = u.to_case_time(k as f64);
        min_distance = min_distance.min(dist);
        contact_steps += (dist < 2.0 * r) as usize;
        if kiss_time.is_none() && dist <= 2.0 * r * 1.05 {
            kiss_time = Some(t);
        }
        if k == (1.0 / u.dt) as u64 {
            let gap = -dy - 2.0 * r;
            drafting = Some((p[0].vel[1], p[1].vel[1]));
            eprintln!(
                "at 1 s: gap closed by {:.3} of its initial {gap0:.1} cells, disc speeds \
                 {:.3e} and {:.3e} m/s",
                1.0 - gap / gap0,
                u.to_case_velocity(p[0].vel[1]),
                u.to_case_velocity(p[1].vel[1])
            );
        }
        // Disc 0 started 40 cells above disc 1; tumbling puts it below.
        if tumbled_at.is_none() && kiss_time.is_some() && dy > 0.5 * r {
            tumbled_at = Some(t);
        }
    }
    let overlap = (2.0 * r - min_distance).max(0.0) / r;
    eprintln!(
        "kissing at {kiss_time:?} s, tumbled (disc 0 below disc 1) at {tumbled_at:?} s, \
         max overlap {overlap:.3e} R, {contact_steps} steps in contact"
    );
    // Drafting: in the lower disc's wake the upper one falls faster (measured at 1 s:
    // 1.47e-2 vs 1.18e-2 m/s; the gap has closed by 36 %).
    let (upper, lower) = drafting.expect("the run lasts over 1 s");
    assert!(
        upper < lower && lower < 0.0,
        "drafting: upper disc {upper:.3e}, lower {lower:.3e} (cells/step)"
    );
    let kiss = kiss_time.expect("the discs must kiss");
    // Paper §3.1: "kissing process is from 1.0 s to 2.5 s, and tumbling process is from
    // 2.5 s to 3.5 s" (measured: kiss at 1.36 s, disc 0 below disc 1 at 2.98 s).
    assert!((1.0..=2.5).contains(&kiss), "kissing at {kiss} s");
    let tumble = tumbled_at.expect("the pair must tumble");
    assert!((2.5..=3.5).contains(&tumble), "tumbled at {tumble} s");
    assert!(contact_steps > 0, "the discs must touch");
    // Measured 7.4e-4 R, sampled every step (the discs stay in contact for ~2500 steps while
    // they kiss); bound ≈ 3×.
    assert!(overlap < 2.2e-3, "overlap {overlap:.3e} R");
}
