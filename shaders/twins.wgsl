// Test kernels, not a render stage: each entry point runs one family of the shared shader
// functions over a buffer of cases, for src/gpu/twin_kernels.rs to compare with the CPU twins
// of the same names. build.rs prepends the shared files, as it does to the stages, and compiles
// every entry point of this file with the pipeline constants' defaults.

@group(1) @binding(0) var<storage, read> twin_cases: array<f32>;
@group(1) @binding(1) var<storage, read_write> twin_results: array<f32>;

// A polynomial case: 64 samples (the cell's 4×4×4, x fastest), the segment's ends a and b in
// the cell's local coordinates, the filter code.
const POLY_CASE: u32 = 72u;
// Per case: the ray polynomial (10 coefficients), root_in_cell, newton_bracketed on [0, 1]
// (when bracketed), golden_section_min (2), poly_value_slope at s = 0.37 (2), interp_gradient
// at a (4).
const POLY_RESULT: u32 = 20u;
const SLOPE_AT: f32 = 0.37;

fn case_samples(base: u32) -> array<vec4<f32>, 16> {
    var s: array<vec4<f32>, 16>;
    for (var r = 0u; r < 16u; r += 1u) {
        let o = base + 4u * r;
        s[r] = vec4<f32>(twin_cases[o], twin_cases[o + 1u], twin_cases[o + 2u], twin_cases[o + 3u]);
    }
    return s;
}

fn case_vec3(o: u32) -> vec3<f32> {
    return vec3<f32>(twin_cases[o], twin_cases[o + 1u], twin_cases[o + 2u]);
}

fn put_vec4(o: u32, v: vec4<f32>) {
    twin_results[o] = v.x;
    twin_results[o + 1u] = v.y;
    twin_results[o + 2u] = v.z;
    twin_results[o + 3u] = v.w;
}

@compute @workgroup_size(64)
fn poly_twins(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = arrayLength(&twin_cases) / POLY_CASE;
    if id.x >= n {
        return;
    }
    let base = id.x * POLY_CASE;
    let samples = case_samples(base);
    let a = case_vec3(base + 64u);
    let b = case_vec3(base + 67u);
    let ikind = u32(twin_cases[base + 70u]);
    let coef = ray_polynomial(samples, ikind, a, b);
    let o = id.x * POLY_RESULT;
    put_vec4(o, coef.c0);
    put_vec4(o + 4u, coef.c1);
    twin_results[o + 8u] = coef.c2.x;
    twin_results[o + 9u] = coef.c2.y;
    twin_results[o + 10u] = root_in_cell(coef);
    let f0 = poly_value_slope(coef, 0.0).x;
    let f1 = poly_value_slope(coef, 1.0).x;
    var newton = -1.0;
    if f0 > 0.0 && f1 <= 0.0 {
        newton = newton_bracketed(coef, 0.0, 1.0, f0, f1);
    }
    twin_results[o + 11u] = newton;
    let m = golden_section_min(coef);
    twin_results[o + 12u] = m.x;
    twin_results[o + 13u] = m.y;
    let vs = poly_value_slope(coef, SLOPE_AT);
    twin_results[o + 14u] = vs.x;
    twin_results[o + 15u] = vs.y;
    put_vec4(o + 16u, interp_gradient(samples, ikind, a));
}

// A box case: the ray's origin and direction, the box's far corner (the near one is 0).
const BOX_CASE: u32 = 9u;

@compute @workgroup_size(64)
fn box_twins(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = arrayLength(&twin_cases) / BOX_CASE;
    if id.x >= n {
        return;
    }
    let base = id.x * BOX_CASE;
    let t = clip_to_box(case_vec3(base), case_vec3(base + 3u), case_vec3(base + 6u));
    twin_results[2u * id.x] = t.x;
    twin_results[2u * id.x + 1u] = t.y;
}

// A brick case: a cell of a stored brick (as floats, exact below 2^24), one spare. Per case:
// cell_samples (64 values, s[j + 4k][i] flattened to i + 4j + 16k), then brick_value at three
// stencil offsets.
const CELL_CASE: u32 = 4u;
const CELL_RESULT: u32 = 67u;

@compute @workgroup_size(64)
fn cell_twins(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    let n = arrayLength(&twin_cases) / CELL_CASE;
    if id.x >= n {
        return;
    }
    let base = id.x * CELL_CASE;
    let cell = vec3<u32>(case_vec3(base));
    let slot = brick_slot(cell);
    let s = cell_samples(slot, cell);
    let o = id.x * CELL_RESULT;
    for (var r = 0u; r < 16u; r += 1u) {
        put_vec4(o + 4u * r, s[r]);
    }
    twin_results[o + 64u] = brick_value(slot, cell, vec3<i32>(-1, -1, -1));
    twin_results[o + 65u] = brick_value(slot, cell, vec3<i32>(2, 2, 2));
    twin_results[o + 66u] = brick_value(slot, cell, vec3<i32>(0, 2, -1));
}
