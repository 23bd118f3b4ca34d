//! Per-operator twin tests: the per-cell LBM operators of shaders/lbm_cell.wgsl (moments,
//! state, equilibrium, MRT and BGK collisions) and each rheology's WGSL (`src/fluid/rheology/*.wgsl`, as the shader
//! generator emits it) against its Rust function, on random cells, on whatever adapter exists
//! (lavapipe in CI). A tiny compute kernel maps a buffer of (ρ, p'xx, p'xy) to (s_ν, |γ̇|).
//! A drift shows at the operator, not after hundreds of steps of a whole run.
//!
//! Agreement "within f32 round-off": |GPU − Rust f32| ≤ C·(κ + 1)·ε_f32·|value| per cell, with
//! κ the cell's condition number (the relative change of |γ̇| per relative change of the
//! stress amplitude, measured on the f64 law) and C = ULPS below. Near the yield surface |γ̇|
//! is ill-conditioned (κ up to ~b/(a ln(b/a))), where a few-ulp difference between the GPU's
//! exp and the CPU's is amplified; elsewhere κ ≈ 1 and the bound is C ulp. s_ν = |γ̇|/A has
//! the same conditioning.
//! Runs under the GPU harness (`harness = false`, `common::gpu_test_main`): without an adapter
//! it fails where `CI` or `ROCKFLOW_REQUIRE_GPU=1` is set and is reported as skipped elsewhere.

mod common;
use common::gpu_test_main;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rockflow::case::Precision;
use rockflow::fluid::rheology::herschel_bulkley::HerschelBulkley;
use rockflow::fluid::rheology::{self, Rheology, RheologyKernel};
use rockflow::fluid::{BoundaryKind, CollisionKind, Geometry};
use rockflow::gpu::context::GpuContext;
use rockflow::gpu::shadergen::{header, ShaderVariant};
use wgpu::util::DeviceExt;

const KERNEL: &str = r#"
@group(0) @binding(0) var<storage, read> cells: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> result: array<vec2<f32>>;
@group(0) @binding(2) var<uniform> coefficients: Rheo;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if (k >= arrayLength(&cells)) {
        return;
    }
    let c = cells[k];
    result[k] = shear_relaxation(c.x, c.y, c.z, coefficients);
}
"#;

/// Runs the rheology's WGSL over `cells` (ρ, p'xx, p'xy, 0) and returns (s_ν, |γ̇|) per cell.
fn run_on_gpu(
    ctx: &GpuContext,
    law: &Rheology,
    cells: &[[f32; 4]],
    coefficients: [f32; 8],
) -> Vec<[f32; 2]> {
    let geo = Geometry::new(
        8,
        8,
        BoundaryKind::Periodic,
        BoundaryKind::Periodic,
        Vec::new(),
    );
    let variant = ShaderVariant::new(&geo, CollisionKind::Mrt, law.kind(), false);
    let source = format!("{}{}{KERNEL}", header(&variant), rheology::wgsl(law.kind()));
    let out = dispatch(
        ctx,
        &source,
        bytemuck::cast_slice(cells),
        bytemuck::cast_slice(&coefficients),
        cells.len() * 8,
        cells.len(),
    );
    bytemuck::pod_collect_to_vec(&out)
}

/// Runs `source`'s `main` (bindings: 0 the input, 1 the result of `out_bytes`, 2 a uniform)
/// over `threads` invocations on `ctx` and returns the result's bytes.
fn dispatch(
    ctx: &GpuContext,
    source: &str,
    input: &[u8],
    uniform: &[u8],
    out_bytes: usize,
    threads: usize,
) -> Vec<u8> {
    let dev = &ctx.device;
    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("twin"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipe = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("twin"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let init = |label, contents: &[u8], usage| {
        dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage,
        })
    };
    let input = init("input", input, wgpu::BufferUsages::STORAGE);
    let uniform = init("uniform", uniform, wgpu::BufferUsages::UNIFORM);
    let bytes = out_bytes as u64;
    let output = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("result"),
        size: bytes,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let staging = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("staging"),
        size: bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let entries: Vec<wgpu::BindGroupEntry> = [&input, &output, &uniform]
        .iter()
        .enumerate()
        .map(|(b, buf)| wgpu::BindGroupEntry {
            binding: b as u32,
            resource: buf.as_entire_binding(),
        })
        .collect();
    let group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("twin"),
        layout: &pipe.get_bind_group_layout(0),
        entries: &entries,
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups((threads as u32).div_ceil(64), 1, 1);
    }
    enc.copy_buffer_to_buffer(&output, 0, &staging, 0, bytes);
    ctx.queue.submit([enc.finish()]);
    staging.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
    dev.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
    let out: Vec<u8> = staging.get_mapped_range(..).unwrap().to_vec();
    out
}

/// Random cells: ρ in [0.95, 1.05], |p'| log-uniform over 1e-10..1e-2 (z from ≪ 1 to ≫ 1 for
/// every law below), random signs and stress direction.
fn random_cells(n: usize) -> Vec<[f32; 4]> {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let mut uniform = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    (0..n)
        .map(|k| {
            if k == 0 {
                return [1.0, 0.0, 0.0, 0.0]; // no stress at all
            }
            let rho = 0.95 + 0.1 * uniform();
            let mag = 10f64.powf(-10.0 + 8.0 * uniform());
            let angle = std::f64::consts::TAU * uniform();
            [
                rho as f32,
                (2.0 * mag * angle.cos()) as f32,
                (mag * angle.sin()) as f32,
                0.0,
            ]
        })
        .collect()
}

fn laws() -> Vec<(&'static str, Rheology, f64)> {
    let hb = |n: f64, k: f64, tau0: f64, cap: Option<f64>| {
        Rheology::HerschelBulkley(HerschelBulkley {
            consistency: k,
            flow_index: n,
            yield_stress: tau0,
            regularization: 1e5,
            max_viscosity: cap,
        })
    };
    vec![
        ("newtonian", Rheology::Newtonian, 0.1),
        (
            "bingham m = 1e5",
            Rheology::Bingham {
                yield_stress: 8e-5,
                regularization: 1e5,
            },
            0.1,
        ),
        (
            "bingham m = 1e8 (the paper's)",
            Rheology::Bingham {
                yield_stress: 2e-6,
                regularization: 1e8,
            },
            0.4,
        ),
        (
            "herschel_bulkley n = 0.6, capped",
            hb(0.6, 9e-3, 8e-5, Some(10.0)),
            0.1,
        ),
        ("herschel_bulkley n = 1.5", hb(1.5, 2.0, 8e-5, None), 0.1),
        (
            "herschel_bulkley n = 0.3, power law",
            hb(0.3, 1e-3, 0.0, Some(50.0)),
            0.1,
        ),
    ]
}

/// Allowed deviation in units of κ-scaled f32 epsilon (see the module doc). Measured on
/// lavapipe (llvmpipe, Mesa 22.3.6): the worst cell uses 0.72 of this bound (46 ulp·(κ + 1)),
/// Bingham and n = 1.5 Herschel–Bulkley just above the series threshold z = 1e-2, where
/// 1 − e^{−z} cancels two digits of the exp difference; max relative deviation 1.1e-5.
const ULPS: f64 = 64.0;

/// Relative change of the f64 |γ̇| when the stress amplitude grows by a relative 1e-6.
fn condition(k64: &RheologyKernel<f64>, c: &[f32; 4]) -> f64 {
    let (rho, pxx, pxy) = (c[0] as f64, c[1] as f64, c[2] as f64);
    let g = k64.relaxation_rate(rho, pxx, pxy).1;
    let h = 1e-6;
    let gh = k64.relaxation_rate(rho, pxx * (1.0 + h), pxy * (1.0 + h)).1;
    if g > 0.0 {
        ((gh - g) / g / h).abs()
    } else {
        1.0
    }
}

fn main() -> std::process::ExitCode {
    gpu_test_main(&[
        (
            "every_rheology_wgsl_matches_its_rust_twin",
            every_rheology_wgsl_matches_its_rust_twin,
        ),
        (
            "every_cell_operator_wgsl_matches_its_rust_twin",
            every_cell_operator_wgsl_matches_its_rust_twin,
        ),
    ])
}

fn every_rheology_wgsl_matches_its_rust_twin() {
    let ctx = GpuContext::new(true, Precision::F32).expect("adapter");
    let cells = random_cells(4096);
    for (name, law, nu_p) in laws() {
        let k32: RheologyKernel<f32> = law.kernel(nu_p);
        let k64: RheologyKernel<f64> = law.kernel(nu_p);
        let gpu = run_on_gpu(&ctx, &law, &cells, k32.gpu_coefficients());
        let (mut worst, mut worst_ratio, mut worst_kappa) = ([0.0f64; 2], 0.0f64, 0.0f64);
        for (c, g) in cells.iter().zip(&gpu) {
            let r32 = k32.relaxation_rate(c[0], c[1], c[2]);
            let r64 = k64.relaxation_rate(c[0] as f64, c[1] as f64, c[2] as f64);
            for (j, (a, b)) in [(r32.0, r64.0), (r32.1, r64.1)].into_iter().enumerate() {
                let gv = g[j] as f64;
                let (a, b) = (a as f64, b);
                assert!(
                    gv.is_finite(),
                    "{name}: GPU output {j} not finite for {c:?}"
                );
                let scale = b.abs().max(1e-30);
                let kappa = condition(&k64, c);
                let bound = ULPS * (kappa + 1.0) * f32::EPSILON as f64 * scale;
                let dev = (gv - a).abs();
                worst[j] = worst[j].max(dev / scale);
                worst_ratio = worst_ratio.max(dev / bound);
                worst_kappa = worst_kappa.max(kappa);
                assert!(
                    dev <= bound,
                    "{name}, cell {c:?}, output {j} (0 = s_ν, 1 = |γ̇|): GPU {gv:e} vs Rust f32 {a:e} \
                     (f64 {b:e}): |Δ| {dev:.2e} > bound {bound:.2e}"
                );
            }
        }
        eprintln!(
            "{name}: max relative |GPU − Rust f32|: s_ν {:.2e}, |γ̇| {:.2e}; worst / bound {worst_ratio:.3}, max κ {worst_kappa:.1} ({})",
            worst[0],
            worst[1],
            ctx.describe()
        );
    }
}

/// The per-cell LBM operators of shaders/lbm_cell.wgsl (as every kernel includes them) on
/// random cells: per cell the conserved moments (δρ, jx, jy), the cell state (ρ, u with the
/// half-force shift), the shifted equilibrium and the MRT and BGK post-collision populations.
const CELL_KERNEL: &str = r#"
@group(0) @binding(0) var<storage, read> cells: array<f32>;
@group(0) @binding(1) var<storage, read_write> result: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if (k >= arrayLength(&cells) / 9u) {
        return;
    }
    var f: array<real, Q>;
    for (var i = 0u; i < Q; i++) {
        f[i] = cells[9u * k + i];
    }
    let m = cell_moments(f);
    let c = cell_state(f, p);
    let feq = equilibrium(c.drho, c.rho, c.ux, c.uy);
    let mrt = collide_mrt(f, c.drho, c.rho, c.ux, c.uy, c.fx, c.fy, c.s_nu, p.rates);
    let bgk = collide_bgk(f, c.drho, c.rho, c.ux, c.uy, c.fx, c.fy, c.s_nu);
    let o = CELL_OUT * k;
    result[o] = m.drho;
    result[o + 1u] = m.jx;
    result[o + 2u] = m.jy;
    result[o + 3u] = c.rho;
    result[o + 4u] = c.ux;
    result[o + 5u] = c.uy;
    for (var i = 0u; i < Q; i++) {
        result[o + 6u + i] = feq[i];
        result[o + 15u + i] = mrt[i];
        result[o + 24u + i] = bgk[i];
    }
}
"#;

/// output; a few ulps from the GPU's division and contractions).
const CELL_ULPS: f64 = 8.0;

/// Values per cell the cell kernel writes.
const CELL_OUT: usize = 33;

/// The Rust twins of [`CELL_KERNEL`]'s outputs for one cell (src/fluid/cell.rs, the one
/// Rust form of each operator, which the scalar and the AVX2 paths instantiate).
fn cell_twin(f: &[f32; 9], p: &rockflow::fluid::collision::CollisionParams<f32>) -> Vec<f32> {
    use rockflow::fluid::cell::{
        cell_moments, collide_bgk, collide_mrt, equilibrium_shifted, momentum,
    };
    let m = cell_moments(f, p);
    let j = momentum(f);
    let mut out = vec![m.drho, j[0], j[1], m.rho, m.u[0], m.u[1]];
    out.extend(equilibrium_shifted(m.drho, m.rho, m.u));
    let (mut mrt, mut bgk) = (*f, *f);
    collide_mrt(&mut mrt, &m, p, p.s_nu);
    collide_bgk(&mut bgk, &m, p.s_nu);
    out.extend(mrt);
    out.extend(bgk);
    out
}

/// Runs [`CELL_KERNEL`] over `cells` (9 populations each) with parameters `params` (the
/// kernel's `Params` row: rates, accel, ρ0, the rheology's coefficients).
fn run_cells_on_gpu(ctx: &GpuContext, cells: &[[f32; 9]], params: &[f32]) -> Vec<f32> {
    let geo = Geometry::new(
        8,
        8,
        BoundaryKind::Periodic,
        BoundaryKind::Periodic,
        Vec::new(),
    );
    let kind = rockflow::fluid::rheology::RheologyKind::Newtonian;
    let variant = ShaderVariant::new(&geo, CollisionKind::Mrt, kind, false);
    let source = format!(
        "{}{}{}\nconst CELL_OUT: u32 = {CELL_OUT}u;\n{CELL_KERNEL}",
        header(&variant),
        rheology::wgsl(kind),
        rockflow::gpu::shadergen::LBM_CELL
    );
    let source = rockflow::gpu::unroll::unroll_direction_loops(&source, 9);
    let out = dispatch(
        ctx,
        &source,
        bytemuck::cast_slice(cells),
        bytemuck::cast_slice(params),
        cells.len() * CELL_OUT * 4,
        cells.len(),
    );
    bytemuck::pod_collect_to_vec(&out)
}

/// Agreement "within f32 round-off" of every per-cell operator with its Rust twin: the same
/// operations in the same order, so |GPU − Rust| ≤ ULPS·ε_f32·S per value with S the scale of
/// the cell's populations and moments (max |f_i|, ρ|u|, ρ): the divisions and the GPU
/// compiler's contractions differ by at most a few ulps of the terms summed. A wrong index,
/// sign or weight in any operator moves its values by O(S) (the random populations are O(1e-2)
/// off equilibrium), 10⁵× the bound.
fn every_cell_operator_wgsl_matches_its_rust_twin() {
    use rockflow::fluid::collision::{CollisionKind as Kind, CollisionParams};
    let ctx = GpuContext::new(true, Precision::F32).expect("adapter");
    let mut rng = ChaCha8Rng::seed_from_u64(0x1b2c3d);
    let mut uniform = |a: f32, b: f32| a + (b - a) * (rng.next_u32() as f32 / u32::MAX as f32);
    let p = CollisionParams::<f32> {
        kind: Kind::Mrt,
        s_e: uniform(1.0, 1.6),
        s_eps: uniform(1.0, 1.6),
        s_q: uniform(1.0, 1.9),
        s_nu: uniform(0.6, 1.9),
        accel: [uniform(-1e-4, 1e-4), uniform(-1e-4, 1e-4)],
        rho0: 1.0,
    };
    let cells: Vec<[f32; 9]> = (0..2048)
        .map(|_| {
            // A shifted equilibrium near rest plus O(1e-2) non-equilibrium parts.
            let (drho, ux, uy) = (uniform(-0.05, 0.05), uniform(-0.1, 0.1), uniform(-0.1, 0.1));
            let feq = rockflow::fluid::cell::equilibrium_shifted(drho, 1.0 + drho, [ux, uy]);
            std::array::from_fn(|i| feq[i] + uniform(-0.01, 0.01) * rockflow::lattice::W[i] as f32)
        })
        .collect();
    let mut params = vec![
        p.s_e, p.s_eps, p.s_q, p.s_nu, p.accel[0], p.accel[1], p.rho0, 0.0,
    ];
    params.extend([0.0f32; 8]);
    let gpu = run_cells_on_gpu(&ctx, &cells, &params);
    let names = ["moments", "state", "equilibrium", "MRT", "BGK"];
    let group = |j: usize| match j {
        0..=2 => 0,
        3..=5 => 1,
        6..=14 => 2,
        15..=23 => 3,
        _ => 4,
    };
    let mut worst = [0.0f64; 5];
    for (k, f) in cells.iter().enumerate() {
        let rust = cell_twin(f, &p);
        let g = &gpu[k * CELL_OUT..(k + 1) * CELL_OUT];
        let scale = f.iter().fold(1.0f32, |m, x| m.max(x.abs())) as f64;
        for j in 0..CELL_OUT {
            let d = (g[j] as f64 - rust[j] as f64).abs() / (f32::EPSILON as f64 * scale);
            assert!(
                g[j].is_finite() && d <= CELL_ULPS,
                "{}: value {j} of cell {k}: GPU {} vs Rust {} ({d:.1} ulp of {scale:.3})",
                names[group(j)],
                g[j],
                rust[j]
            );
            worst[group(j)] = worst[group(j)].max(d);
        }
    }
    for (n, w) in names.iter().zip(worst) {
        eprintln!("{n}: worst {w:.2} ulp of the cell's scale");
    }
}
