//! Candidate contact pairs kept across DEM steps (a Verlet list). The cell list of
//! `neighbours` is rebuilt and walked once per list: it yields the pairs within contact
//! distance plus a skin, and until some disc has moved half the skin from where it was then,
//! no pair outside the list can touch. Each step then tests the listed pairs only.
//!
//! The contacts are resolved in exactly the order the cell list, rebuilt at the step's
//! positions, would have yielded them (`CellList::pair_order`), so the forces sum in the
//! same order and the DEM stays bitwise what it was with a cell list per step.
//!
//! Measured (`rockflow bench --coupled`, 1 000 discs of R = 2 at 512², 2 substeps): rebuilding
//! and walking the cell list took 0.03 + 0.04 ms of each 0.06 ms substep; the discs move about
//! 5e-5 cell per step there, so the list is built once.

use super::neighbours::CellList;
use super::{DemDomain, Particle};

/// The skin as a fraction of R_ref, the largest moving radius: pairs within
/// R_i + R_j + 0.4·R_ref are listed, and the list is rebuilt once a disc has moved 0.2·R_ref.
const SKIN_PER_RADIUS: f64 = 0.4;

/// Slack of the displacement test, in cells: far above the round-off of a centre distance
/// (about 1e-12 cells on grids of 10⁴ cells).
const SLACK: f64 = 1e-6;

/// A disc as the list was built for it: centre, radius (bits) and whether fixed.
type Built = ([f64; 2], u64, bool);

/// The listed pairs and what they were built from.
#[derive(Clone, Debug, Default)]
pub struct PairList {
    /// The cell list with bins widened by the skin.
    grid: CellList,
    /// Listed pairs lie within contact distance plus this, as built.
    skin: f64,
    domain: Option<DemDomain>,
    built: Vec<Built>,
    pairs: Vec<(usize, usize)>,
    builds: u64,
}

impl PairList {
    /// Brings the list up to date with the discs; true when it was built again (the discs'
    /// radii, flags or count changed, or one moved half the skin).
    pub fn refresh(&mut self, particles: &[Particle], domain: &DemDomain) -> bool {
        if self.holds(particles, domain) {
            return false;
        }
        self.grid
            .rebuild_with_skin(particles, domain, SKIN_PER_RADIUS);
        self.skin = SKIN_PER_RADIUS * self.grid.r_ref();
        self.pairs.clear();
        let (pairs, skin) = (&mut self.pairs, self.skin);
        self.grid.for_each_pair(particles, |i, j| {
            let (a, b) = (&particles[i], &particles[j]);
            let s = domain.separation(a.pos, b.pos);
            let reach = a.radius + b.radius + skin;
            if s[0] * s[0] + s[1] * s[1] < reach * reach {
                pairs.push((i, j));
            }
        });
        self.built.clear();
        self.built.extend(
            particles
                .iter()
                .map(|p| (p.pos, p.radius.to_bits(), p.fixed)),
        );
        self.domain = Some(*domain);
        self.builds += 1;
        true
    }

    /// Whether every pair that may touch is listed: the same discs and box as built, and
    /// each disc less than half the skin from where it was (a wrap across a periodic seam
    /// counts as a long move).
    fn holds(&self, particles: &[Particle], domain: &DemDomain) -> bool {
        let allowed = 0.5 * self.skin - SLACK;
        if self.domain != Some(*domain) || self.built.len() != particles.len() || allowed <= 0.0 {
            return false;
        }
        particles
            .iter()
            .zip(&self.built)
            .all(|(p, &(pos, radius, fixed))| {
                let (ex, ey) = (p.pos[0] - pos[0], p.pos[1] - pos[1]);
                p.radius.to_bits() == radius
                    && p.fixed == fixed
                    && ex * ex + ey * ey < allowed * allowed
            })
    }

    /// The pairs (i < j) that may touch, as the cell list yielded them when built.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// How many times the list was built.
    pub fn builds(&self) -> u64 {
        self.builds
    }
}

#[cfg(test)]
mod tests {
    use super::super::{contact, Dem, DemDomain, DemParams, Particle};
    use super::*;

    /// The touching pairs as the DEM found them before the pair list: a cell list rebuilt
    /// and walked at every step, its pairs in the order it yields them.
    fn touching_by_cell_list(dem: &mut Dem) {
        let mut grid = CellList::default();
        grid.rebuild(&dem.particles, &dem.domain);
        let mut pairs = Vec::new();
        grid.for_each_pair(&dem.particles, |i, j| pairs.push((i, j)));
        dem.touching.clear();
        for (k, (i, j)) in pairs.into_iter().enumerate() {
            let (a, b) = (&dem.particles[i], &dem.particles[j]);
            let sep = dem.domain.separation(a.pos, b.pos);
            if let Some(kin) = contact::disc_disc(a, b, sep) {
                dem.touching.push(([k, 0, 0, 0, 0, 0], i, j, kin));
            }
        }
    }

    /// Every disc's state bit for bit.
    fn bits(dem: &Dem) -> Vec<[u64; 8]> {
        dem.particles
            .iter()
            .map(|p| {
                [
                    p.pos[0],
                    p.pos[1],
                    p.vel[0],
                    p.vel[1],
                    p.omega,
                    p.contact_force[0],
                    p.contact_force[1],
                    p.contact_torque,
                ]
                .map(f64::to_bits)
            })
            .collect()
    }

    /// 4 000 steps of 260 discs (R 1–2.5) falling into a pile on the floor of a box periodic
    /// across x, thrown sideways across the seam, among fixed discs and two rocks larger
    /// than any moving disc: the DEM with the pair list equals the DEM with a cell list per
    /// step bit for bit — every disc's state, the contacts in order and the tangential
    /// springs — while building the list far fewer times than it steps.
    #[test]
    fn pair_list_steps_equal_a_cell_list_per_step() {
        let domain = DemDomain {
            lx: 80.0,
            ly: 60.0,
            wall_x: false,
            wall_y: true,
        };
        let params = DemParams {
            gravity: [0.0, -2e-3],
            substeps: 1,
            stiffness_normal: 2.0,
            stiffness_tangential: 1.0,
            damping_normal: 0.3,
            damping_tangential: 0.3,
            friction: 0.5,
            fluid_density: 1.0,
            fluid_acceleration: [0.0; 2],
            normal_force: Default::default(),
        };
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut ps = Vec::new();
        for k in 0..260 {
            let (i, j) = (k % 20, k / 20);
            let pos = [2.0 + 4.0 * i as f64, 4.0 + 4.2 * j as f64];
            let mut p = Particle::new(pos, 1.0 + 1.5 * uniform(), 2.0);
            p.vel = [0.3 * (uniform() - 0.5), 0.0];
            p.fixed = k % 37 == 5;
            ps.push(p);
        }
        for (x, y) in [(20.0, 8.0), (79.0, 10.0)] {
            ps.push(Particle {
                fixed: true,
                ..Particle::new([x, y], 7.0, 2.0)
            });
        }
        let mut listed = Dem::new(ps.clone(), params.clone(), domain);
        let mut reference = Dem::new(ps, params, domain);
        let (steps, mut contacts, mut rock_contacts) = (4000, 0, 0);
        for step in 0..steps {
            listed.step(0.5);
            touching_by_cell_list(&mut reference);
            reference.step_with_touching(0.5);
            let (a, b) = (bits(&listed), bits(&reference));
            let first = a.iter().zip(&b).position(|(x, y)| x != y);
            assert!(first.is_none(), "step {step}: disc {first:?} differs");
            assert_eq!(listed.contacts(), reference.contacts(), "step {step}");
            assert_eq!(listed.save(), reference.save(), "step {step}");
            contacts += listed.contacts().len();
            rock_contacts += listed
                .contacts()
                .iter()
                .filter(|c| matches!(c.key.partner, contact::Partner::Disc(j) if j >= 260))
                .count();
        }
        let builds = listed.pair_list_builds();
        assert!(
            contacts > 100_000,
            "the pile was dense: {contacts} contacts"
        );
        assert!(
            rock_contacts > 1000,
            "the rocks were touched: {rock_contacts}"
        );
        assert!(builds < steps / 4, "the list was built {builds} times");
        eprintln!("{contacts} contacts, {rock_contacts} with rocks, {builds} builds");
    }
}
