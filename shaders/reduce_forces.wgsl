// Sums each disc's per-entry forces over its region of the covered-cell entries, one thread
// per disc in entry order (a fixed order, and no workgroup barriers), so a step reads back
// three floats per disc; and empties the moving discs' covered-cell list for the next step.
// K cases: one thread per global disc (a disc of a case that does not step keeps its forces),
// and thread c < K empties case c's moving list when it steps. CaseControl comes from the
// generated header.

// DiscStatic comes from shadergen.rs (COVER_TYPES).

@group(0) @binding(0) var<storage, read> entry_force: array<f32>;
@group(0) @binding(1) var<storage, read> disc_static: array<DiscStatic>;
// Per disc: fx, fy, torque.
@group(0) @binding(2) var<storage, read_write> disc_force: array<f32>;
// The covered-cell list lengths (shaders/cover.wgsl): the moving discs' list is used up.
@group(0) @binding(3) var<storage, read_write> list_count: array<u32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let k = gid.x + gid.y * groups.x * 64u;
    if (k < arrayLength(&control) && control[k].step != 0u) {
        list_count[4u * k + 1u] = 0u;
    }
    if (k >= arrayLength(&disc_static)) {
        return;
    }
    if (control[disc_case[k]].step == 0u) {
        return;
    }
    let st = disc_static[k];
    var sum = vec3<f32>(0.0, 0.0, 0.0);
    for (var e = st.offset; e < st.offset + st.side * st.side; e++) {
        sum += vec3<f32>(entry_force[3u * e], entry_force[3u * e + 1u], entry_force[3u * e + 2u]);
    }
    disc_force[3u * k] = sum.x;
    disc_force[3u * k + 1u] = sum.y;
    disc_force[3u * k + 2u] = sum.z;
}
@group(0) @binding(4) var<storage, read> control: array<CaseControl>;
@group(0) @binding(5) var<storage, read> disc_case: array<u32>;
