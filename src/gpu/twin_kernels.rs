//! Twins that run (after rust-gpu's difftests): the test kernels of shaders/twins.wgsl run the
//! shared shader functions (the ray polynomial and its evaluation, the gradient, the three root
//! finders, the box clip, the stencil reads of the bricks) over a few thousand cases on the
//! Vulkan device, and each result is compared with the CPU twin of the same name, within the tolerances stated at each test (the
//! shaders compute in single precision, the CPU in double; intended differences are the third
//! column of `shaders::twins::TWINS`). Validation is on: a validation message fails the test.

use super::buffer::Buffer;
use super::context::{GpuContext, GpuOptions};
use super::shaders::MAX_BRICK_PARTS;
use crate::cpu::roots::{golden_section_min, newton_bracketed, root_in_cell, MinSearch};
use crate::cpu::traverse::clip_to_box;
use crate::field::gpu_layout::{BrickLayout, BRICK, BRICK_WORDS, EMPTY};
use crate::field::{cell_coefficients, Field, FieldKind};
use crate::interp::ray_poly::{poly_value_slope, ray_polynomial};
use crate::render::Filter;
use anyhow::{Context, Result};
use ash::vk;
use glam::{DMat4, DVec3};
use gpu_allocator::MemoryLocation;
use std::ffi::CStr;

/// The test kernels, every entry point in one module (build.rs).
const TWINS_SPIRV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/twins.spv"));
/// The same with the brick values in four bindings (`BRICK_PARTS` = 4).
const TWINS_PARTS4_SPIRV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/twins_parts4.spv"));

/// Per case of `poly_twins`: floats in (64 samples, a, b, the filter code, one spare) and out.
const POLY_CASE: usize = 72;
const POLY_RESULT: usize = 20;
/// Where `poly_twins` evaluates `poly_value_slope`.
const SLOPE_AT: f64 = 0.37;
const BOX_CASE: usize = 9;
const CASES: usize = 4096;

/// Run `entry` of the test kernels once per case (`cases.len() / case_len` invocations) and
/// return its `results` floats. `stage_buffers` are bound in group 0 at their binding numbers
/// (the stages' bindings, for the kernels that read the field's bricks).
fn run_kernel(
    ctx: &GpuContext,
    entry: &CStr,
    spirv: &[u8],
    stage_buffers: &[(u32, &Buffer)],
    cases: &[f32],
    case_len: usize,
    results: usize,
) -> Result<Vec<f32>> {
    let dev = &ctx.device;
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let mut input = Buffer::with_data(ctx, "twin cases", bytemuck::cast_slice(cases), usage)?;
    let mut output = Buffer::new(
        ctx,
        "twin results",
        4 * results as u64,
        usage,
        MemoryLocation::GpuToCpu,
    )?;
    let code = ash::util::read_spv(&mut std::io::Cursor::new(spirv))
        .context("reading the test kernels' SPIR-V")?;
    let binding = |b: u32| {
        vk::DescriptorSetLayoutBinding::default()
            .binding(b)
            .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
            .descriptor_count(1)
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
    };
    let stage_bindings: Vec<_> = stage_buffers.iter().map(|&(b, _)| binding(b)).collect();
    let bindings = [binding(0), binding(1)];
    // SAFETY (this block): object creation, one submission and its wait on a live device with
    // valid create infos; every object is destroyed after the fence signalled.
    let out = unsafe {
        // The kernels' own buffers are group 1; group 0 holds the stages' buffers they read.
        let stage_layout = dev.create_descriptor_set_layout(
            &vk::DescriptorSetLayoutCreateInfo::default().bindings(&stage_bindings),
            None,
        )?;
        let set_layout = dev.create_descriptor_set_layout(
            &vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings),
            None,
        )?;
        let layouts = [stage_layout, set_layout];
        let pipeline_layout = dev.create_pipeline_layout(
            &vk::PipelineLayoutCreateInfo::default().set_layouts(&layouts),
            None,
        )?;
        let module =
            dev.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&code), None)?;
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(entry);
        let pipeline = dev
            .create_compute_pipelines(
                vk::PipelineCache::null(),
                &[vk::ComputePipelineCreateInfo::default()
                    .stage(stage)
                    .layout(pipeline_layout)],
                None,
            )
            .map_err(|(_, e)| anyhow::anyhow!("creating the {entry:?} pipeline: {e}"))?[0];
        let sizes = [vk::DescriptorPoolSize {
            ty: vk::DescriptorType::STORAGE_BUFFER,
            descriptor_count: 2 + stage_buffers.len() as u32,
        }];
        let pool = dev.create_descriptor_pool(
            &vk::DescriptorPoolCreateInfo::default()
                .max_sets(2)
                .pool_sizes(&sizes),
            None,
        )?;
        let sets = dev.allocate_descriptor_sets(
            &vk::DescriptorSetAllocateInfo::default()
                .descriptor_pool(pool)
                .set_layouts(&layouts),
        )?;
        let whole = |b: &Buffer| {
            [vk::DescriptorBufferInfo::default()
                .buffer(b.raw)
                .range(vk::WHOLE_SIZE)]
        };
        let infos: Vec<(vk::DescriptorSet, u32, [vk::DescriptorBufferInfo; 1])> = stage_buffers
            .iter()
            .map(|&(b, buffer)| (sets[0], b, whole(buffer)))
            .chain([(sets[1], 0, whole(&input)), (sets[1], 1, whole(&output))])
            .collect();
        let writes: Vec<vk::WriteDescriptorSet> = infos
            .iter()
            .map(|(set, b, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(*set)
                    .dst_binding(*b)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(info)
            })
            .collect();
        dev.update_descriptor_sets(&writes, &[]);
        let (command_pool, cb) = ctx.command_buffer()?;
        let fence = dev.create_fence(&vk::FenceCreateInfo::default(), None)?;
        dev.begin_command_buffer(
            cb,
            &vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
        )?;
        dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, pipeline);
        dev.cmd_bind_descriptor_sets(
            cb,
            vk::PipelineBindPoint::COMPUTE,
            pipeline_layout,
            0,
            &sets,
            &[],
        );
        let invocations = (cases.len() / case_len) as u32;
        dev.cmd_dispatch(cb, invocations.div_ceil(64), 1, 1);
        dev.cmd_pipeline_barrier(
            cb,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::PipelineStageFlags::HOST,
            vk::DependencyFlags::empty(),
            &[vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                .dst_access_mask(vk::AccessFlags::HOST_READ)],
            &[],
            &[],
        );
        dev.end_command_buffer(cb)?;
        dev.queue_submit(
            ctx.queue,
            &[vk::SubmitInfo::default().command_buffers(&[cb])],
            fence,
        )?;
        dev.wait_for_fences(&[fence], true, u64::MAX)?;
        let out: Vec<f32> = bytemuck::pod_collect_to_vec(&output.read()?[..4 * results]);
        dev.destroy_fence(fence, None);
        dev.destroy_command_pool(command_pool, None);
        dev.destroy_descriptor_pool(pool, None);
        dev.destroy_pipeline(pipeline, None);
        dev.destroy_shader_module(module, None);
        dev.destroy_pipeline_layout(pipeline_layout, None);
        dev.destroy_descriptor_set_layout(set_layout, None);
        dev.destroy_descriptor_set_layout(stage_layout, None);
        out
    };
    input.destroy(ctx);
    output.destroy(ctx);
    ctx.check_validation()?;
    Ok(out)
}

fn context() -> GpuContext {
    GpuContext::new(&GpuOptions {
        validation: true,
        ..GpuOptions::default()
    })
    .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)")
}

/// A small deterministic generator (the cases are the same on every run).
struct Cases(u64);

impl Cases {
    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }

    fn point(&mut self, lo: f64, hi: f64) -> DVec3 {
        DVec3::new(
            self.uniform(lo, hi),
            self.uniform(lo, hi),
            self.uniform(lo, hi),
        )
    }
}

/// One `poly_twins` case: the 4×4×4 samples around a cell (`samples[i + 4j + 16k]` at offset
/// (i−1, j−1, k−1)), the segment in the cell's local coordinates, the filter.
struct PolyCase {
    samples: [f64; 64],
    a: DVec3,
    b: DVec3,
    filter: Filter,
}

/// Cells a surface crosses as the renderers meet them: the distance to a sphere (radius 1–6
/// voxels) or a plane through the cell or within half a voxel of it, with no, a little or much
/// noise (0, 0.02, 0.3 voxel); the sign chosen so the segment starts outside (the renderers
/// multiply by the side sign first).
fn poly_cases(n: usize) -> Vec<PolyCase> {
    let mut r = Cases(7);
    (0..n)
        .map(|c| {
            // The surface passes within half a voxel of a point of the cell.
            let near = r.point(0.0, 1.0);
            let normal = r.point(-1.0, 1.0).normalize_or(DVec3::X);
            let radius = r.uniform(1.0, 6.0);
            let centre = near + normal * (radius + r.uniform(-0.5, 0.5));
            let offset = normal.dot(near) + r.uniform(-0.5, 0.5);
            let noise = [0.0, 0.02, 0.3][c % 3];
            let mut samples = [0.0; 64];
            for (n, v) in samples.iter_mut().enumerate() {
                let p = DVec3::new(
                    (n % 4) as f64 - 1.0,
                    ((n / 4) % 4) as f64 - 1.0,
                    (n / 16) as f64 - 1.0,
                );
                let smooth = if c % 2 == 0 {
                    (p - centre).length() - radius
                } else {
                    p.dot(normal) - offset
                };
                *v = f64::from((smooth + noise * r.uniform(-1.0, 1.0)) as f32);
            }
            let (a, b) = (r.point(0.0, 1.0), r.point(0.0, 1.0));
            let filter = if c % 5 == 4 {
                Filter::Trilinear
            } else {
                Filter::Tricubic
            };
            if ray_polynomial(&samples, filter, a, b)[0] < 0.0 {
                for v in &mut samples {
                    *v = -*v;
                }
            }
            PolyCase {
                samples,
                a: a.as_vec3().as_dvec3(),
                b: b.as_vec3().as_dvec3(),
                filter,
            }
        })
        .collect()
}

fn filter_code(f: Filter) -> f32 {
    super::shaders::filter_code(f) as f32
}

/// The interpolant's value and gradient at `p` from the 64 samples, through the field and the
/// corner derivatives the CPU renderer uses.
fn cpu_gradient(case: &PolyCase, p: DVec3) -> (f64, DVec3) {
    let values: Vec<f32> = case.samples.iter().map(|&v| v as f32).collect();
    let field = Field::from_values([4, 4, 4], &values, DMat4::IDENTITY, FieldKind::Binary);
    let c = cell_coefficients(&field, 1, 1, 1);
    crate::cpu::interp_gradient(case.filter, &c, p)
}

/// `ray_polynomial` (and `axis_weights` in it), `poly_value_slope`, `interp_gradient`,
/// `newton_bracketed`, `golden_section_min` and `root_in_cell` on 4096 cells, against the CPU.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn the_interpolant_and_root_finding_match_their_cpu_twins() {
    let ctx = context();
    let cases = poly_cases(CASES);
    let mut input = Vec::with_capacity(CASES * POLY_CASE);
    for c in &cases {
        input.extend(c.samples.iter().map(|&v| v as f32));
        input.extend(c.a.as_vec3().to_array());
        input.extend(c.b.as_vec3().to_array());
        input.push(filter_code(c.filter));
        input.push(0.0);
    }
    let out = run_kernel(
        &ctx,
        c"poly_twins",
        TWINS_SPIRV,
        &[],
        &input,
        POLY_CASE,
        CASES * POLY_RESULT,
    )
    .expect("running poly_twins");
    let mut roots = [0usize; 3];
    for (n, (case, got)) in cases.iter().zip(out.chunks(POLY_RESULT)).enumerate() {
        let got: Vec<f64> = got.iter().map(|&v| f64::from(v)).collect();
        // Single-precision sums of products of samples and weights (each |w| ≤ 1.5): errors
        // of a few ulps of the samples' size (measured on lavapipe: at most 2.7e-7 of it).
        let scale = case.samples.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let tol = 2e-6 * scale;
        let coef = ray_polynomial(&case.samples, case.filter, case.a, case.b);
        for (m, (&g, &w)) in got[..10].iter().zip(&coef).enumerate() {
            assert!(
                (g - w).abs() <= tol,
                "case {n}: ray_polynomial s^{m}: {g} vs {w}"
            );
        }
        let (v, d) = poly_value_slope(&coef, SLOPE_AT);
        assert!(
            (got[14] - v).abs() <= tol,
            "case {n}: poly_value_slope value"
        );
        assert!(
            (got[15] - d).abs() <= 10.0 * tol,
            "case {n}: poly_value_slope slope"
        );
        let (gv, gg) = cpu_gradient(case, case.a);
        // (value, d/dx, d/dy, d/dz).
        let want = [gv, gg.x, gg.y, gg.z];
        for (a, (&g, &w)) in got[16..20].iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() <= tol,
                "case {n}: interp_gradient [{a}]: {g} vs {w}"
            );
        }

        let phi = |s: f64| poly_value_slope(&coef, s).0;
        let phi_d = |s: f64| poly_value_slope(&coef, s);
        // A GPU root is a root of the CPU's polynomial: its residual within the polynomial's
        // single-precision noise.
        let is_root = |s: f64| phi(s).abs() <= 4.0 * tol;
        let (f0, d0) = phi_d(0.0);
        let f1 = phi(1.0);
        let newton = got[11];
        if f0 > 0.0 && f1 <= 0.0 {
            let (want, _) = newton_bracketed(phi_d, 0.0, 1.0, f0, f1, None, 1e-6);
            assert!(
                (newton - want).abs() <= 2e-5 || is_root(newton),
                "case {n}: newton_bracketed {newton} vs {want}"
            );
        } else if f0.abs() > tol && f1.abs() > tol {
            assert_eq!(newton, -1.0, "case {n}: newton_bracketed without a bracket");
        }
        let (search, _) = golden_section_min(phi, 0.0, 1.0, 1e-4);
        let (gs, gm) = (got[12], got[13]);
        match search {
            MinSearch::Crossed { t, value } => assert!(
                (gs - t).abs() <= 1e-4 && gm <= tol || value > -tol && gs < 0.0,
                "case {n}: golden_section_min crossed at {t} ({value}), GPU {gs} ({gm})"
            ),
            MinSearch::Positive { value, .. } => assert!(
                gs < 0.0 && (gm - value).abs() <= tol || value < tol && gm <= tol,
                "case {n}: golden_section_min positive {value}, GPU {gs} ({gm})"
            ),
        }
        let (want, _) = root_in_cell(phi, phi_d, 0.0, 1.0, f0, d0, None, 1e-6);
        let got_root = (got[10] >= 0.0).then_some(got[10]);
        match (got_root, want) {
            (Some(g), Some(w)) => {
                roots[0] += 1;
                // Both stop within 1e-6 of the root (measured: 1.6e-6 apart at most).
                assert!(
                    (g - w).abs() <= 2e-5 || is_root(g),
                    "case {n}: root_in_cell {g} vs {w}"
                );
            }
            (None, None) => roots[1] += 1,
            // Only a ray grazing the surface may be decided differently: the minimum within
            // the polynomial's noise of zero.
            (g, w) => {
                roots[2] += 1;
                let (search, _) = golden_section_min(phi, 0.0, 1.0, 1e-6);
                let min = match search {
                    MinSearch::Crossed { value, .. } | MinSearch::Positive { value, .. } => value,
                };
                assert!(
                    min.abs() <= 4.0 * tol || g.is_some_and(is_root),
                    "case {n}: root_in_cell GPU {g:?}, CPU {w:?} (minimum {min})"
                );
            }
        }
    }
    // The cases reach every branch: roots found, rays that miss, and only a few grazing ones.
    assert!(roots[0] > CASES / 5 && roots[1] > CASES / 5, "{roots:?}");
    assert!(roots[2] <= CASES / 100, "{roots:?}");
}

/// `clip_to_box` on 4096 rays (some with zero direction components, some missing the box).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn the_box_clip_matches_its_cpu_twin() {
    let ctx = context();
    let mut r = Cases(11);
    let mut rays = Vec::with_capacity(CASES);
    for c in 0..CASES {
        let hi = r.point(1.0, 40.0);
        let o = r.point(-20.0, 60.0);
        // Towards a point near the box (most rays hit it, some pass beside it).
        let aim = r.point(-0.3, 1.3) * hi;
        let mut d = (aim - o).normalize_or(DVec3::X);
        // A third of the rays run parallel to one or two of the box's faces.
        if c % 3 == 0 {
            d[c % 2] = 0.0;
        }
        if c % 9 == 0 {
            d[2] = 0.0;
        }
        let [o, d, hi] = [o, d, hi].map(|v| v.as_vec3().as_dvec3());
        rays.push((o, d, hi));
    }
    let input: Vec<f32> = rays
        .iter()
        .flat_map(|(o, d, hi)| [o, d, hi].into_iter().flat_map(|v| v.as_vec3().to_array()))
        .collect();
    let out = run_kernel(
        &ctx,
        c"box_twins",
        TWINS_SPIRV,
        &[],
        &input,
        BOX_CASE,
        2 * CASES,
    )
    .expect("box_twins");
    let mut hits = 0;
    for (n, ((o, d, hi), got)) in rays.iter().zip(out.chunks(2)).enumerate() {
        let (t0, t1) = (f64::from(got[0]), f64::from(got[1]));
        let scale = 1.0 + (t0.abs().max(t1.abs()));
        match clip_to_box(*o, *d, DVec3::ZERO, *hi) {
            Some((w0, w1)) => {
                hits += 1;
                assert!(
                    (t0 - w0).abs() <= 1e-5 * scale && (t1 - w1).abs() <= 1e-5 * scale,
                    "ray {n}: [{t0}, {t1}] vs [{w0}, {w1}]"
                );
            }
            // A miss, or an interval of (nearly) no length the GPU may keep.
            None => assert!(
                t0 > t1 || t1 - t0 <= 1e-5 * scale,
                "ray {n}: GPU [{t0}, {t1}]"
            ),
        }
    }
    assert!(hits > CASES / 10 && hits < CASES - CASES / 10, "{hits}");
}

mod stencil_reads;
