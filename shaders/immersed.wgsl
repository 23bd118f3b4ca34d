// ---- Immersed moving boundary (Noble–Torczynski), mirrors src/fluid/imb.rs ----
// Compiled only for scenes whose discs or immersed obstacles cover cells; appended after
// shaders/lbm_step.wgsl (whose `enter_case`, `params`, `solid_base` and bindings it uses).
// The covered cells come from shaders/cover.wgsl, which rasterised the discs on the device:
// every disc owns a fixed region of `entries` (its bounding box), an entry names the cell it
// covers with its ε and torque arm, each cell lists up to MAX_SLOTS entries, and the covered
// cells are listed (the rocks' at covered_cells[0 .. list_count[0]], the moving discs' at
// covered_cells[F .. F + list_count[1]], F = list_count[2]). With discs, `main` skips the
// covered cells (is_covered); `covered_main`, run after it, computes each listed cell from the
// same input populations with the partially saturated collision, and writes the force each
// slot's disc received there.
// MAX_SLOTS, DISC_STATE (floats per disc in `disc_state`: x_hi, x_lo, y_hi, y_lo, vx, vy,
// omega), NO_CELL and NO_PARTICLE come from the generated header.

// Entry comes from shadergen.rs (COVER_TYPES), shared with the rasteriser.

@group(1) @binding(0) var<storage, read> entries: array<Entry>;
// Per entry: fx, fy, torque on its disc from its cell (zero when the cell dropped it).
@group(1) @binding(1) var<storage, read_write> entry_force: array<f32>;
// Per cell: the rocks' entries, the moving discs' entries.
@group(1) @binding(2) var<storage, read_write> cell_count: array<u32>;
@group(1) @binding(3) var<storage, read> cell_slots: array<u32>;
@group(1) @binding(4) var<storage, read> disc_state: array<f32>;
@group(1) @binding(5) var<storage, read> covered_cells: array<u32>;
@group(1) @binding(6) var<storage, read> list_count: array<u32>;


// A cell's two slot entries in the CPU's order: by disc index, or, when three or more discs
// cover the cell, the two of largest ε (ties by index). `n` counts the entries listed.
struct Slots {
    e0: u32,
    e1: u32,
    n: u32,
}

// Whether entry a goes before entry b by disc index.
fn before_by_disc(a: u32, b: u32) -> bool {
    return entries[a].disc < entries[b].disc;
}

// Whether entry a goes before entry b by ε descending, then disc index.
fn before_by_eps(a: u32, b: u32) -> bool {
    let ea = entries[a].eps;
    let eb = entries[b].eps;
    return ea > eb || (ea == eb && before_by_disc(a, b));
}

fn cell_entries(cell: u32) -> Slots {
    let n = min(cell_count[2u * (solid_base + cell)] + cell_count[2u * (solid_base + cell) + 1u], MAX_SLOTS);
    let base = (solid_base + cell) * MAX_SLOTS;
    var sl = Slots(cell_slots[base], NO_CELL, n);
    if (n == 2u) {
        let b = cell_slots[base + 1u];
        if (before_by_disc(b, sl.e0)) {
            sl.e1 = sl.e0;
            sl.e0 = b;
        } else {
            sl.e1 = b;
        }
    } else if (n > 2u) {
        // Three or more discs (rare: contacts): the best two by ε, then index.
        for (var s = 1u; s < n; s++) {
            let c = cell_slots[base + s];
            if (before_by_eps(c, sl.e0)) {
                sl.e1 = sl.e0;
                sl.e0 = c;
            } else if (sl.e1 == NO_CELL || before_by_eps(c, sl.e1)) {
                sl.e1 = c;
            }
        }
    }
    return sl;
}

// The discs' total solid fraction of a cell over its two slots, capped at 1.
fn covered_fraction(cell: u32) -> f32 {
    let sl = cell_entries(cell);
    if (sl.n == 0u) {
        return 0.0;
    }
    var e = entries[sl.e0].eps;
    if (sl.e1 != NO_CELL) {
        e += entries[sl.e1].eps;
    }
    return min(e, 1.0);
}

// Thread index in a (possibly 2-D) dispatch of 64-wide workgroups.
fn flat_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 64u;
}

// The listed covered cell of thread i, or NO_CELL: the rocks' list, then the moving discs'.
fn listed_cell(i: u32) -> u32 {
    let rocks = list_count[4u * case_id];
    if (i < rocks) {
        return covered_cells[case_cover[case_id].list_base + i];
    }
    if (i - rocks < list_count[4u * case_id + 1u]) {
        return covered_cells[case_cover[case_id].list_base + list_count[4u * case_id + 2u] + i - rocks];
    }
    return NO_CELL;
}


// The partially saturated share of one slot: B·Ω^s_i for its disc's surface velocity at the
// cell, and the force (fx, fy, torque) on the disc from this cell.
struct SlotTerm {
    d: array<real, Q>,
    force: vec3<f32>,
}

fn slot_term(f: array<real, Q>, feq_fluid: array<real, Q>, drho: real, rho: real, e: u32, b: real) -> SlotTerm {
    let en = entries[e];
    let k = (record_base + en.disc) * DISC_STATE;
    let omega = disc_state[k + 6u];
    let usx = real(disc_state[k + 4u] - omega * en.ry);
    let usy = real(disc_state[k + 5u] + omega * en.rx);
    var t: SlotTerm;
    var mx: real = 0.0;
    var my: real = 0.0;
    for (var i = 0u; i < Q; i++) {
        let o = OPP[i];
        let term = b * (f[o] - f[i] + equilibrium_at(i, drho, rho, usx, usy) - feq_fluid[o]);
        t.d[i] = term;
        mx = mx + term * real(CX[i]);
        my = my + term * real(CY[i]);
    }
    // The shielded share B of the cell's body force goes to the disc (see imb.rs).
    let ffx = -f32(mx) + f32(b * rho * real(params.accel.x));
    let ffy = -f32(my) + f32(b * rho * real(params.accel.y));
    t.force = vec3<f32>(ffx, ffy, en.rx * ffy - en.ry * ffx);
    return t;
}

fn write_force(e: u32, force: vec3<f32>) {
    entry_force[3u * e] = force.x;
    entry_force[3u * e + 1u] = force.y;
    entry_force[3u * e + 2u] = force.z;
}

@compute @workgroup_size(64, 1, 1)
fn covered_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let stepping = enter_case(case_index(gid.z));
    record_base = case_cover[case_id].record_base;
    if (!stepping) {
        return;
    }
    let cell = listed_cell(flat_index(gid, groups));
    // The second test is never true (solids are not covered); it keeps the group-0 layout
    // the same as `main`'s.
    if (cell == NO_CELL || solid[solid_base + cell] >= 1.0) {
        return;
    }
    let sl = cell_entries(cell);
    let f = gather(i32(cell % NX), i32(cell / NX), cell);
    let two = sl.e1 != NO_CELL;
    let eps0 = entries[sl.e0].eps;
    var eps1: f32 = 0.0;
    if (two) {
        eps1 = entries[sl.e1].eps;
    }
    if (sl.n > 2u) {
        // Entries beyond the two slots (three discs on the cell) get no force from it.
        for (var s = 0u; s < sl.n; s++) {
            let c = cell_slots[(solid_base + cell) * MAX_SLOTS + s];
            if (c != sl.e0 && c != sl.e1) {
                write_force(c, vec3<f32>(0.0, 0.0, 0.0));
            }
        }
    }
    var st: CellState;
    var fluid = f;
    if (eps0 >= 1.0 && !two) {
        st = covered_state(f, params);
    } else {
        st = cell_state(f, params);
        fluid = collide(f, st, params);
    }
    let tmh = 1.0 / st.s_nu - 0.5;
    let feq_fluid = equilibrium(st.drho, st.rho, st.ux, st.uy);
    var b0 = nt_weight(eps0, tmh);
    var b1: real = 0.0;
    if (two) {
        b1 = nt_weight(eps1, tmh);
    }
    let total = b0 + b1;
    if (total > 1.0) {
        b0 = b0 / total;
        b1 = b1 / total;
    }
    let keep = 1.0 - (b0 + b1);
    var out: array<real, Q>;
    for (var i = 0u; i < Q; i++) {
        out[i] = f[i] + keep * (fluid[i] - f[i]);
    }
    let t0 = slot_term(f, feq_fluid, st.drho, st.rho, sl.e0, b0);
    for (var i = 0u; i < Q; i++) {
        out[i] = out[i] + t0.d[i];
    }
    write_force(sl.e0, t0.force);
    if (two) {
        let t1 = slot_term(f, feq_fluid, st.drho, st.rho, sl.e1, b1);
        for (var i = 0u; i < Q; i++) {
            out[i] = out[i] + t1.d[i];
        }
        write_force(sl.e1, t1.force);
    }
    store(cell, out);
    // The moving discs' counts are used up: the next rasterisation starts from zero.
    cell_count[2u * (solid_base + cell) + 1u] = 0u;
}
// The per-case table of the coupled cases (src/gpu/layout.rs, CaseCover).
@group(1) @binding(7) var<storage, read> case_cover: array<CaseCover>;
// The case's first record in `disc_state` (set by `covered_main`).
var<private> record_base: u32;
