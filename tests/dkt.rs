//! Drafting–kissing–tumbling (paper §3.1, shipped `cases/dkt_newtonian.toml` exactly): the
//! upper disc drafts in the lower one's wake, the gap closes to contact ("kissing", centre
//! distance within 5 % of 2R) between 1.0 s and 2.5 s, then the pair tumbles so the initially
//! upper disc ends up lower; contacts never overlap more than 5 % of the radius.

mod common;
use common::*;

#[test]
fn drafting_kissing_tumbling_sequence() {
    let c = shipped("dkt_newtonian.toml", &[]);
    let (scene, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
    let u = scene.derived.units;
    let ly = c.domain.ny as f64;
    let r = scene.particles[0].radius;
    let every = 20u64;
    let mut kiss_time = None;
    let mut min_distance = f64::INFINITY;
    let mut tumbled_at = None;
    for k in 1..=(3.5 / u.dt / every as f64) as u64 {
        s.advance(every).unwrap();
        let p = s.particle_rows();
        let dx = p[1].pos[0] - p[0].pos[0];
        let mut dy = p[1].pos[1] - p[0].pos[1];
        dy -= ly * (dy / ly).round();
        let dist = dx.hypot(dy);
        let t = u.to_case_time((k * every) as f64);
        min_distance = min_distance.min(dist);
        if kiss_time.is_none() && dist <= 2.0 * r * 1.05 {
            kiss_time = Some(t);
        }
        // Disc 0 started 40 cells above disc 1; tumbling puts it below.
        if tumbled_at.is_none() && kiss_time.is_some() && dy > 0.5 * r {
            tumbled_at = Some(t);
        }
    }
    let overlap = (2.0 * r - min_distance).max(0.0) / r;
    eprintln!("kissing at {kiss_time:?} s, tumbled (disc 0 below disc 1) at {tumbled_at:?} s, max overlap {overlap:.3} R");
    let kiss = kiss_time.expect("the discs must kiss");
    assert!((1.0..=2.5).contains(&kiss), "kissing at {kiss} s");
    assert!(tumbled_at.is_some(), "the pair must tumble");
    assert!(overlap < 0.05, "overlap {overlap:.3} R");
}
