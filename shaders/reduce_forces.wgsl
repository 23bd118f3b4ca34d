// Sums the per-covered-cell forces of each disc (one thread per disc) over the list of
// (entry, slot) pairs that belong to it, so a step downloads three floats per disc.

@group(0) @binding(0) var<storage, read> cell_force: array<f32>;
// Disc k owns pairs offsets[k] .. offsets[k + 1] of `pairs` (each entry·2 + slot).
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read> pairs: array<u32>;
// Per disc: fx, fy, torque.
@group(0) @binding(3) var<storage, read_write> disc_force: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if (k + 1u >= arrayLength(&offsets)) {
        return;
    }
    var sum = vec3<f32>(0.0, 0.0, 0.0);
    for (var p = offsets[k]; p < offsets[k + 1u]; p++) {
        let base = (pairs[p] >> 1u) * 6u + (pairs[p] & 1u) * 3u;
        sum += vec3<f32>(cell_force[base], cell_force[base + 1u], cell_force[base + 2u]);
    }
    disc_force[k * 3u] = sum.x;
    disc_force[k * 3u + 1u] = sum.y;
    disc_force[k * 3u + 2u] = sum.z;
}
