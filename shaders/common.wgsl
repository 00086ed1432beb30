// Shared by every pass: parameters, bindings, field access, the interpolants as polynomials along
// a ray, root finding and traversal. A function with a CPU twin has its name (src/cpu, src/interp,
// src/field, src/render); the test in src/gpu/shaders.rs lists every shader function as a twin,
// with the file of the twin, or as GPU-only, with why. build.rs prepends this file to each stage.

struct Params {
    eye_world: vec4<f32>,
    eye_index: vec4<f32>,
    // Camera basis in world space; right and up are pre-scaled by tan(fov/2)·aspect and tan(fov/2).
    cam_fwd: vec4<f32>,
    cam_right: vec4<f32>,
    cam_up: vec4<f32>,
    // Columns of the world -> field-index linear map.
    w2i_x: vec4<f32>,
    w2i_y: vec4<f32>,
    w2i_z: vec4<f32>,
    // Field voxels (padded) xyz; w = cells per brick edge.
    field_dims: vec4<u32>,
    // Bricks per axis xyz; w = number of pixels.
    brick_dims: vec4<u32>,
    // width, height, slots per brick-value binding (BRICK_PARTS > 1), unused (mode and filter
    // are the pipeline constants MODE, FILTER)
    image: vec4<u32>,
    // clipping planes, unused, bits per label index (8 or 16), unused (normals and labels are
    // the pipeline constants NORMALS, LABELS)
    flags: vec4<u32>,
    // step size (voxels), edge factor, pixel footprint per unit t, headlight (1) or fixed light (0)
    misc: vec4<f32>,
    light: vec4<f32>,
    // ambient, diffuse, specular, shininess
    material: vec4<f32>,
    colour: vec4<f32>,
    background: vec4<f32>,
    // Clipping planes (Q.flags.x of them), keeping n·p <= w: in field index space (n not unit)
    // and in world space (n unit, pointing out of the kept side).
    clip_index: array<vec4<f32>, 6>,
    clip_world: array<vec4<f32>, 6>,
}

// A storage buffer, not a uniform: lavapipe would inline uniform values and compile a shader
// variant for every frame's parameters (see src/gpu/params.rs).
@group(0) @binding(0) var<storage, read> P: Params;
// Each entry point copies P here first: lavapipe runs every storage-buffer load as a loop over
// the SIMD lanes, so P is read once per invocation rather than at every use.
var<private> Q: Params;
// Per brick: its slot in the pool, or EMPTY (| INSIDE) | the chessboard distance in bricks to the
// nearest stored brick, when it holds no candidate cell.
@group(0) @binding(1) var<storage, read> brick_table: array<u32>;
// Per slot: the APRON³ field values around the brick's cells (voxels -1 ..= BRICK + 1) as half
// floats, two per word; each x row two vec4<u32> halves, values 0..=7 and values 4..=11, so that
// any stencil row lies in one of them (src/field/gpu_layout.rs).
// A device binds at most maxStorageBufferRange bytes per binding: beyond that the slots are cut
// into BRICK_PARTS parts of Q.image.z slots each, parts 1.. in brick_values_1..3 (bound to a
// placeholder when unused).
@group(0) @binding(2) var<storage, read> brick_values: array<vec4<u32>>;
@group(0) @binding(13) var<storage, read> brick_values_1: array<vec4<u32>>;
@group(0) @binding(14) var<storage, read> brick_values_2: array<vec4<u32>>;
@group(0) @binding(15) var<storage, read> brick_values_3: array<vec4<u32>>;
// Per slot: BRICK³ candidate bits (the paper's rule: corner signs differ).
@group(0) @binding(3) var<storage, read> brick_cells: array<u32>;
// Per pixel after pass 1: t ≥ 0 hit, MISS, or NOT_CAST.
@group(0) @binding(4) var<storage, read_write> hits: array<f32>;
// Per pixel after the fill pass: world hit point, w = 1 hit / 0 miss.
@group(0) @binding(5) var<storage, read_write> points: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> normals: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> rgba: array<u32>;
// rays cast, interpolant evaluations, candidate cells, pixels to re-cast
@group(0) @binding(8) var<storage, read_write> counters: array<atomic<u32>>;
// Pixels the fill pass found on suspected edges, cast by the re-cast pass.
@group(0) @binding(9) var<storage, read_write> recast_list: array<u32>;
// Workgroup counts of the re-cast dispatch (x, 1, 1), raised by the fill pass.
@group(0) @binding(10) var<storage, read_write> recast_groups: array<atomic<u32>>;

// Pinned to src/field/gpu_layout.rs by a test.
const BRICK: u32 = 8u;
const APRON: u32 = 11u;
const ROW_WORDS: u32 = 8u;
const BRICK_WORDS: u32 = 968u;
const APRON_VOXELS: u32 = 1331u;
const BRICK_BITS_WORDS: u32 = 16u;
const EMPTY: u32 = 0x80000000u;
const INSIDE: u32 = 0x40000000u;
const DISTANCE_MASK: u32 = 0xffu;
const MISS: f32 = -1.0;
// A hit deeper than this inside (voxels) is a clipping cap, not the surface (render::CAP_DEPTH).
const CAP_DEPTH: f32 = 0.02;
// How far from a plane a cap may be, in pixel footprints (render::CAP_TOLERANCE).
const CAP_TOLERANCE: f32 = 0.5;
const NOT_CAST: f32 = -2.0;
const MODE_STEP: u32 = 0u;
const MODE_FULL: u32 = 1u;
const MODE_HIT_INTERP: u32 = 2u;
const MODE_HIT_INTERP_EDGES: u32 = 3u;
const MODE_COARSE3: u32 = 4u;
const FILTER_TRICUBIC: u32 = 0u;
const INV_PHI: f32 = 0.618034;

// Pipeline constants: build.rs compiles each stage once per combination it uses, so that the
// driver drops the paths not taken (lavapipe would otherwise run every branch, masked).
// MODE: MODE_* above; FILTER: FILTER_TRICUBIC or 1 (trilinear); NORMALS: 0 image-space,
// 1 gradient; LABELS: colour hits by label.
override MODE: u32 = MODE_FULL;
override FILTER: u32 = FILTER_TRICUBIC;
override NORMALS: u32 = 1u;
override LABELS: bool = false;
// BRICK_PARTS: 1 (every slot in brick_values) or 4 (see the bindings above).
override BRICK_PARTS: u32 = 1u;

// ---- camera -------------------------------------------------------------------------------

fn ray_dir(x: u32, y: u32) -> vec3<f32> {
    let w = f32(Q.image.x);
    let h = f32(Q.image.y);
    let sx = 2.0 * (f32(x) + 0.5) / w - 1.0;
    let sy = 1.0 - 2.0 * (f32(y) + 0.5) / h;
    return normalize(Q.cam_fwd.xyz + Q.cam_right.xyz * sx + Q.cam_up.xyz * sy);
}

fn to_index_vector(v: vec3<f32>) -> vec3<f32> {
    return Q.w2i_x.xyz * v.x + Q.w2i_y.xyz * v.y + Q.w2i_z.xyz * v.z;
}

fn to_index_point(p: vec3<f32>) -> vec3<f32> {
    return Q.eye_index.xyz + to_index_vector(p - Q.eye_world.xyz);
}

// ---- field access -------------------------------------------------------------------------

fn cell_dims() -> vec3<u32> {
    return Q.field_dims.xyz - vec3<u32>(1u);
}

fn brick_slot(cell: vec3<u32>) -> u32 {
    let b = cell / BRICK;
    return brick_table[b.x + Q.brick_dims.x * (b.y + Q.brick_dims.y * b.z)];
}

fn is_candidate(slot: u32, cell: vec3<u32>) -> bool {
    let l = cell % BRICK;
    let n = l.x + BRICK * (l.y + BRICK * l.z);
    return (brick_cells[slot * BRICK_BITS_WORDS + (n >> 5u)] & (1u << (n & 31u))) != 0u;
}

// The vec4<u32> index within a slot's values where the stored row (y, z) of its apron begins.
fn row_start(y: u32, z: u32) -> u32 {
    return (ROW_WORDS / 4u) * (y + APRON * z);
}

// The vec4<u32> at index `w` of a slot's values, from the binding that holds the slot.
fn brick_word(slot: u32, w: u32) -> vec4<u32> {
    if BRICK_PARTS == 1u {
        return brick_values[slot * (BRICK_WORDS / 4u) + w];
    }
    let per = Q.image.z;
    let i = (slot % per) * (BRICK_WORDS / 4u) + w;
    switch slot / per {
        case 0u: { return brick_values[i]; }
        case 1u: { return brick_values_1[i]; }
        case 2u: { return brick_values_2[i]; }
        default: { return brick_values_3[i]; }
    }
}

// Field value of voxel cell + o, o in -1 ..= 2 per axis, from the cell's brick.
fn brick_value(slot: u32, cell: vec3<u32>, o: vec3<i32>) -> f32 {
    let q = vec3<u32>(vec3<i32>(cell % BRICK) + o + vec3<i32>(1));
    let half = select(0u, 1u, q.x >= 8u);
    let i = q.x - 4u * half;
    let w = brick_word(slot, row_start(q.y, q.z) + half);
    let pair = unpack2x16float(select(select(w.x, w.y, i >= 2u), select(w.z, w.w, i >= 6u), i >= 4u));
    return select(pair.x, pair.y, (i & 1u) == 1u);
}

// One stencil row, values first ..= first + 3 of the eight half floats in w (first = 0..4).
fn stencil_row(w: vec4<u32>, first: u32) -> vec4<f32> {
    let a = unpack2x16float(w.x);
    let b = unpack2x16float(w.y);
    let c = unpack2x16float(w.z);
    let d = unpack2x16float(w.w);
    switch first {
        case 0u: { return vec4<f32>(a, b); }
        case 1u: { return vec4<f32>(a.y, b, c.x); }
        case 2u: { return vec4<f32>(b, c); }
        case 3u: { return vec4<f32>(b.y, c, d.x); }
        default: { return vec4<f32>(c, d); }
    }
}

// The 4×4×4 field values around a cell, one x row per vec4: s[j + 4k][i] is voxel
// cell + (i-1, j-1, k-1) (the CPU twin's flat s[i + 4j + 16k]). One load per row: the row half
// that holds the stencil's four values. Written out row by row: lavapipe runs dynamically
// indexed private arrays as per-lane loops, so every stencil index here is a constant.
fn cell_samples(slot: u32, cell: vec3<u32>) -> array<vec4<f32>, 16> {
    let l = cell % BRICK;
    let half = select(0u, 1u, l.x > 4u);
    let f = l.x - 4u * half;
    let base = row_start(l.y, l.z) + half;
    let ry = ROW_WORDS / 4u;
    let rz = (ROW_WORDS / 4u) * APRON;
    return array<vec4<f32>, 16>(
        stencil_row(brick_word(slot, base), f), stencil_row(brick_word(slot, base + ry), f),
        stencil_row(brick_word(slot, base + 2u * ry), f),
        stencil_row(brick_word(slot, base + 3u * ry), f),
        stencil_row(brick_word(slot, base + rz), f), stencil_row(brick_word(slot, base + rz + ry), f),
        stencil_row(brick_word(slot, base + rz + 2u * ry), f),
        stencil_row(brick_word(slot, base + rz + 3u * ry), f),
        stencil_row(brick_word(slot, base + 2u * rz), f),
        stencil_row(brick_word(slot, base + 2u * rz + ry), f),
        stencil_row(brick_word(slot, base + 2u * rz + 2u * ry), f),
        stencil_row(brick_word(slot, base + 2u * rz + 3u * ry), f),
        stencil_row(brick_word(slot, base + 3u * rz), f),
        stencil_row(brick_word(slot, base + 3u * rz + ry), f),
        stencil_row(brick_word(slot, base + 3u * rz + 2u * ry), f),
        stencil_row(brick_word(slot, base + 3u * rz + 3u * ry), f),
    );
}

// ---- interpolants -------------------------------------------------------------------------
// The tricubic Hermite interpolant with central-difference derivatives equals the tensor-product
// Catmull-Rom spline of the 4×4×4 samples; trilinear uses the middle two samples per axis.

// Weights of the four samples (offsets -1..2) along one axis, each a cubic in s for the
// coordinate x(s) = x0 + dx·s: component m is the coefficient of s^m.
fn axis_weights(ikind: u32, x0: f32, dx: f32) -> array<vec4<f32>, 4> {
    let x1 = vec4<f32>(x0, dx, 0.0, 0.0);
    let x2 = vec4<f32>(x0 * x0, 2.0 * x0 * dx, dx * dx, 0.0);
    let x3 = vec4<f32>(x0 * x0 * x0, 3.0 * x0 * x0 * dx, 3.0 * x0 * dx * dx, dx * dx * dx);
    let one = vec4<f32>(1.0, 0.0, 0.0, 0.0);
    if ikind == FILTER_TRICUBIC {
        return array<vec4<f32>, 4>(
            -0.5 * x1 + x2 - 0.5 * x3,
            one - 2.5 * x2 + 1.5 * x3,
            0.5 * x1 + 2.0 * x2 - 1.5 * x3,
            -0.5 * x2 + 0.5 * x3,
        );
    }
    return array<vec4<f32>, 4>(vec4<f32>(0.0), one - x1, x1, vec4<f32>(0.0));
}

// A polynomial of degree ≤ 9 in s, coefficients lowest first: c0 holds s⁰..s³, c1 s⁴..s⁷,
// c2.xy s⁸, s⁹ (the CPU twin's [f64; 10]). Vectors, not an array: no dynamic indexing.
struct RayPoly {
    c0: vec4<f32>,
    c1: vec4<f32>,
    c2: vec4<f32>,
}

// A polynomial of degree ≤ 6: lo holds s⁰..s³, hi s⁴..s⁶.
struct Sextic {
    lo: vec4<f32>,
    hi: vec4<f32>,
}

// The cubic sum_i w[i](s)·row[i] (coefficients lowest first).
fn row_cubic(w: array<vec4<f32>, 4>, row: vec4<f32>) -> vec4<f32> {
    return w[0] * row.x + w[1] * row.y + w[2] * row.z + w[3] * row.w;
}

// acc + q·g for cubics q and g.
fn add_cubic_product(acc: Sextic, q: vec4<f32>, g: vec4<f32>) -> Sextic {
    var r = acc;
    r.lo += q.x * g + vec4<f32>(0.0, q.y * g.xyz) + vec4<f32>(0.0, 0.0, q.z * g.xy)
        + vec4<f32>(0.0, 0.0, 0.0, q.w * g.x);
    r.hi += vec4<f32>(q.y * g.w, 0.0, 0.0, 0.0) + vec4<f32>(q.z * g.zw, 0.0, 0.0)
        + vec4<f32>(q.w * g.yzw, 0.0);
    return r;
}

// acc + r·h for a cubic r and a sextic h.
fn add_sextic_product(acc: RayPoly, r: vec4<f32>, h: Sextic) -> RayPoly {
    var p = acc;
    p.c0 += r.x * h.lo + vec4<f32>(0.0, r.y * h.lo.xyz) + vec4<f32>(0.0, 0.0, r.z * h.lo.xy)
        + vec4<f32>(0.0, 0.0, 0.0, r.w * h.lo.x);
    p.c1 += r.x * h.hi + r.y * vec4<f32>(h.lo.w, h.hi.xyz) + r.z * vec4<f32>(h.lo.zw, h.hi.xy)
        + r.w * vec4<f32>(h.lo.yzw, h.hi.x);
    p.c2 += vec4<f32>(r.z * h.hi.z + r.w * h.hi.y, r.w * h.hi.z, 0.0, 0.0);
    return p;
}

// One z plane of the stencil (rows r0..r3 at y offsets -1..2) contracted along x and y.
fn plane_polynomial(wx: array<vec4<f32>, 4>, wy: array<vec4<f32>, 4>, r0: vec4<f32>, r1: vec4<f32>,
                    r2: vec4<f32>, r3: vec4<f32>) -> Sextic {
    var h = Sextic(vec4<f32>(0.0), vec4<f32>(0.0));
    h = add_cubic_product(h, wy[0], row_cubic(wx, r0));
    h = add_cubic_product(h, wy[1], row_cubic(wx, r1));
    h = add_cubic_product(h, wy[2], row_cubic(wx, r2));
    h = add_cubic_product(h, wy[3], row_cubic(wx, r3));
    return h;
}

// The interpolant along the segment p(s) = a + (b - a)·s, s in [0, 1], of one cell (local
// coordinates): a polynomial of degree ≤ 9 in s.
fn ray_polynomial(samples: array<vec4<f32>, 16>, ikind: u32, a: vec3<f32>, b: vec3<f32>) -> RayPoly {
    let s = samples;
    let wx = axis_weights(ikind, a.x, b.x - a.x);
    let wy = axis_weights(ikind, a.y, b.y - a.y);
    let wz = axis_weights(ikind, a.z, b.z - a.z);
    var c = RayPoly(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    c = add_sextic_product(c, wz[0], plane_polynomial(wx, wy, s[0], s[1], s[2], s[3]));
    c = add_sextic_product(c, wz[1], plane_polynomial(wx, wy, s[4], s[5], s[6], s[7]));
    c = add_sextic_product(c, wz[2], plane_polynomial(wx, wy, s[8], s[9], s[10], s[11]));
    c = add_sextic_product(c, wz[3], plane_polynomial(wx, wy, s[12], s[13], s[14], s[15]));
    return c;
}

// The polynomial times a sign.
fn scaled_poly(p: RayPoly, k: f32) -> RayPoly {
    return RayPoly(p.c0 * k, p.c1 * k, p.c2 * k);
}

// Value (x) and derivative (y) of the polynomial at s, by Horner's rule.
fn poly_value_slope(p: RayPoly, s: f32) -> vec2<f32> {
    var v = p.c2.y;
    var d = 0.0;
    d = d * s + v; v = v * s + p.c2.x;
    d = d * s + v; v = v * s + p.c1.w;
    d = d * s + v; v = v * s + p.c1.z;
    d = d * s + v; v = v * s + p.c1.y;
    d = d * s + v; v = v * s + p.c1.x;
    d = d * s + v; v = v * s + p.c0.w;
    d = d * s + v; v = v * s + p.c0.z;
    d = d * s + v; v = v * s + p.c0.y;
    d = d * s + v; v = v * s + p.c0.x;
    return vec2<f32>(v, d);
}

// Value, d/dx and d/dy of one z plane at the point whose x weights are xv (value) and xd
// (derivative) and y weights yv, yd.
fn plane_gradient(xv: vec4<f32>, xd: vec4<f32>, yv: vec4<f32>, yd: vec4<f32>, r0: vec4<f32>,
                  r1: vec4<f32>, r2: vec4<f32>, r3: vec4<f32>) -> vec3<f32> {
    let a = vec4<f32>(dot(xv, r0), dot(xv, r1), dot(xv, r2), dot(xv, r3));
    let ad = vec4<f32>(dot(xd, r0), dot(xd, r1), dot(xd, r2), dot(xd, r3));
    return vec3<f32>(dot(yv, a), dot(yv, ad), dot(yd, a));
}

// Value and gradient (field index coordinates) of the interpolant at local point p of a cell.
fn interp_gradient(samples: array<vec4<f32>, 16>, ikind: u32, p: vec3<f32>) -> vec4<f32> {
    let s = samples;
    // Weights at p (the s⁰ coefficients) and their derivatives (the s¹ coefficients).
    let wx = axis_weights(ikind, p.x, 1.0);
    let wy = axis_weights(ikind, p.y, 1.0);
    let wz = axis_weights(ikind, p.z, 1.0);
    let xv = vec4<f32>(wx[0].x, wx[1].x, wx[2].x, wx[3].x);
    let xd = vec4<f32>(wx[0].y, wx[1].y, wx[2].y, wx[3].y);
    let yv = vec4<f32>(wy[0].x, wy[1].x, wy[2].x, wy[3].x);
    let yd = vec4<f32>(wy[0].y, wy[1].y, wy[2].y, wy[3].y);
    // Separable contraction: x within each row, then y within each plane, then z.
    let p0 = plane_gradient(xv, xd, yv, yd, s[0], s[1], s[2], s[3]);
    let p1 = plane_gradient(xv, xd, yv, yd, s[4], s[5], s[6], s[7]);
    let p2 = plane_gradient(xv, xd, yv, yd, s[8], s[9], s[10], s[11]);
    let p3 = plane_gradient(xv, xd, yv, yd, s[12], s[13], s[14], s[15]);
    return vec4<f32>(wz[0].x * p0 + wz[1].x * p1 + wz[2].x * p2 + wz[3].x * p3,
                     wz[0].y * p0.x + wz[1].y * p1.x + wz[2].y * p2.x + wz[3].y * p3.x);
}

// ---- root finding (CPU twins: src/cpu/roots.rs) ------------------------------------------

// Newton-Raphson in the bracket [a, b] with f(a) > 0 >= f(b), safeguarded by bisection.
fn newton_bracketed(coef: RayPoly, a0: f32, b0: f32, fa: f32, fb: f32) -> f32 {
    var a = a0;
    var b = b0;
    var x = a + (b - a) * fa / (fa - fb);
    if !(x > a && x < b) {
        x = 0.5 * (a + b);
    }
    for (var it = 0; it < 40; it += 1) {
        let vd = poly_value_slope(coef, x);
        if vd.x == 0.0 {
            return x;
        }
        if vd.x > 0.0 {
            a = x;
        } else {
            b = x;
        }
        if b - a <= 1e-6 {
            return select(x, b, vd.x > 0.0);
        }
        var next = x - vd.x / vd.y;
        if !(vd.y != 0.0 && next > a && next < b) {
            next = 0.5 * (a + b);
        }
        if abs(next - x) <= 2.5e-7 {
            return next;
        }
        x = next;
    }
    return 0.5 * (a + b);
}

// Golden-section search for the minimum on [0, 1]; returns the first sample found <= 0 as
// (s, value), or (-1, min) when the minimum stays positive.
fn golden_section_min(coef: RayPoly) -> vec2<f32> {
    var a = 0.0;
    var b = 1.0;
    var c = b - INV_PHI * (b - a);
    var d = a + INV_PHI * (b - a);
    var fc = poly_value_slope(coef, c).x;
    var fd = poly_value_slope(coef, d).x;
    for (var it = 0; it < 40; it += 1) {
        if fc <= 0.0 {
            return vec2<f32>(c, fc);
        }
        if fd <= 0.0 {
            return vec2<f32>(d, fd);
        }
        if b - a <= 1e-4 {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = poly_value_slope(coef, c).x;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = poly_value_slope(coef, d).x;
        }
    }
    return vec2<f32>(-1.0, min(fc, fd));
}

// The case analysis of SPEC §4 on one cell's polynomial (already multiplied by the side sign):
// the root's s in [0, 1], or -1.
fn root_in_cell(coef: RayPoly) -> f32 {
    let vin = poly_value_slope(coef, 0.0);
    if vin.x <= 0.0 {
        return 0.0;
    }
    let fout = poly_value_slope(coef, 1.0).x;
    if fout <= 0.0 {
        return newton_bracketed(coef, 0.0, 1.0, vin.x, fout);
    }
    if vin.y >= 0.0 {
        return -1.0;
    }
    let m = golden_section_min(coef);
    if m.x < 0.0 {
        return -1.0;
    }
    return newton_bracketed(coef, 0.0, m.x, vin.x, m.y);
}

// ---- traversal ----------------------------------------------------------------------------

const BIG: f32 = 3.0e38;

// [t0, t1] where o + t·d lies in the box [0, hi], t0 >= 0; t0 > t1 when it misses.
// Branch-free slab test (SIMD lanes stay together).
fn clip_to_box(o: vec3<f32>, d: vec3<f32>, hi: vec3<f32>) -> vec2<f32> {
    let moving = d != vec3<f32>(0.0);
    let inv = 1.0 / select(vec3<f32>(1.0), d, moving);
    let ta = (vec3<f32>(0.0) - o) * inv;
    let tb = (hi - o) * inv;
    let lo_t = select(vec3<f32>(-BIG), min(ta, tb), moving);
    let hi_t = select(vec3<f32>(BIG), max(ta, tb), moving);
    let outside = !moving & ((o < vec3<f32>(0.0)) | (o > hi));
    if any(outside) {
        return vec2<f32>(1.0, 0.0);
    }
    return vec2<f32>(max(0.0, max(lo_t.x, max(lo_t.y, lo_t.z))), min(hi_t.x, min(hi_t.y, hi_t.z)));
}

struct Walk {
    cell: vec3<i32>,
    step: vec3<i32>,
    t_max: vec3<f32>,
    t_delta: vec3<f32>,
}

// DDA set-up (Amanatides & Woo) over a grid of cells of edge `size`, starting at parameter t,
// the first cell clamped to [lo, hi]. Vector form: no per-axis branches or dynamic indexing.
fn walk_start(o: vec3<f32>, d: vec3<f32>, t: f32, size: f32, lo: vec3<i32>, hi: vec3<i32>) -> Walk {
    var w: Walk;
    let p = (o + d * t) / size;
    w.cell = clamp(vec3<i32>(floor(p)), lo, hi);
    let pos = d > vec3<f32>(0.0);
    let moving = d != vec3<f32>(0.0);
    w.step = select(select(vec3<i32>(0), vec3<i32>(-1), d < vec3<f32>(0.0)), vec3<i32>(1), pos);
    let dd = select(vec3<f32>(1.0), d, moving);
    w.t_delta = select(vec3<f32>(BIG), size / abs(dd), moving);
    let next = vec3<f32>(w.cell + select(vec3<i32>(0), vec3<i32>(1), pos));
    w.t_max = select(vec3<f32>(BIG), vec3<f32>(t) + (next - p) * size / dd, moving);
    return w;
}

// The axis the walk leaves the current cell by (the smallest t_max; x before y before z).
fn walk_mask(w: Walk) -> vec3<bool> {
    let m = w.t_max;
    let mx = m.x <= m.y && m.x <= m.z;
    let my = !mx && m.y <= m.z;
    return vec3<bool>(mx, my, !mx && !my);
}

fn walk_exit(w: Walk) -> f32 {
    return min(w.t_max.x, min(w.t_max.y, w.t_max.z));
}

fn walk_advance(w: Walk) -> Walk {
    var n = w;
    let m = walk_mask(w);
    n.cell = w.cell + select(vec3<i32>(0), w.step, m);
    n.t_max = w.t_max + select(vec3<f32>(0.0), w.t_delta, m);
    return n;
}

// Sign of the field where the ray starts (+1 outside, -1 inside).
fn start_sign(o: vec3<f32>, d: vec3<f32>, t0: f32) -> f32 {
    let p = o + d * t0;
    let cell = vec3<u32>(clamp(vec3<i32>(floor(p)), vec3<i32>(0), vec3<i32>(cell_dims()) - vec3<i32>(1)));
    let slot = brick_slot(cell);
    if (slot & EMPTY) != 0u {
        return select(1.0, -1.0, (slot & INSIDE) != 0u);
    }
    var v = brick_value(slot, cell, vec3<i32>(0));
    if is_candidate(slot, cell) {
        let local = p - vec3<f32>(cell);
        v = interp_gradient(cell_samples(slot, cell), FILTER, local).x;
        atomicAdd(&counters[1], 1u);
    }
    return select(-1.0, 1.0, v > 0.0);
}

// Constant-step sampling state carried across cells (the baseline mode).
struct Steps {
    last_t: f32,
    last_v: f32,
    hit: f32,
    evals: u32,
}

// Constant-step sampling inside one candidate cell: samples at t0 + n·dt in [tc, tc_out].
fn step_cell(st: Steps, samples: array<vec4<f32>, 16>, base: vec3<f32>, o: vec3<f32>, d: vec3<f32>, t0: f32, dt: f32,
             tc: f32, tc_out: f32, sign: f32) -> Steps {
    var r = st;
    var n = ceil((tc - t0) / dt);
    for (var g = 0; g < 4096; g += 1) {
        let t = t0 + n * dt;
        if t > tc_out {
            break;
        }
        let v = sign * interp_gradient(samples, FILTER, o + d * t - base).x;
        r.evals += 1u;
        if v <= 0.0 {
            r.hit = t;
            if r.last_t >= 0.0 {
                r.hit = r.last_t + (t - r.last_t) * r.last_v / (r.last_v - v);
            }
            return r;
        }
        r.last_t = t;
        r.last_v = v;
        n += 1.0;
    }
    return r;
}

// What is left of [t0, t1] on the kept side of every clipping plane: (t0, t1, 1 when t0 is on a
// plane else 0); t0 > t1 when nothing is. CPU twin: render::clip_interval.
fn clip_interval(o: vec3<f32>, d: vec3<f32>, t0: f32, t1: f32) -> vec3<f32> {
    var lo = t0;
    var hi = t1;
    var entered = 0.0;
    for (var k = 0u; k < Q.flags.x; k += 1u) {
        let pl = Q.clip_index[k];
        let s = pl.w - dot(pl.xyz, o);
        let v = dot(pl.xyz, d);
        if v == 0.0 {
            if s < 0.0 {
                return vec3<f32>(1.0, 0.0, 0.0);
            }
        } else if v > 0.0 {
            hi = min(hi, s / v);
        } else if s / v > lo {
            lo = s / v;
            entered = 1.0;
        }
    }
    return vec3<f32>(lo, hi, entered);
}

// Cast one ray (field index space; t is world distance): the hit's t, or MISS.
// One flat loop in which every iteration is one step, over a brick or over a cell, so that
// neighbouring invocations (SIMD lanes) stay on the same kind of work.
fn cast_ray(o: vec3<f32>, d: vec3<f32>) -> f32 {
    atomicAdd(&counters[0], 1u);
    let cd = vec3<i32>(cell_dims());
    let boxed = clip_to_box(o, d, vec3<f32>(Q.field_dims.xyz - vec3<u32>(1u)));
    if boxed.x > boxed.y {
        return MISS;
    }
    let range = clip_interval(o, d, boxed.x, boxed.y);
    if range.x > range.y {
        return MISS;
    }
    let t0 = range.x;
    let t1 = range.y;
    let sign = start_sign(o, d, t0);
    if range.z > 0.0 && sign < 0.0 {
        // The ray enters the kept part through a plane, inside the mask: the cap.
        return t0;
    }
    let step_mode = MODE == MODE_STEP;
    var steps = Steps(-1.0, 0.0, MISS, 0u);
    let dt = Q.misc.x / length(d);
    var evals = 0u;
    var cands = 0u;
    let bhi = vec3<i32>(Q.brick_dims.xyz) - vec3<i32>(1);
    var bw = walk_start(o, d, t0, f32(BRICK), vec3<i32>(0), bhi);
    var cw = bw;
    var in_brick = false;
    var slot = EMPTY;
    var lo = vec3<i32>(0);
    var hi = vec3<i32>(0);
    var t = t0;
    var result = MISS;
    // Outer loop: one candidate cell per iteration. Inner loop: cheap traversal steps (over a brick
    // or a cell) until the next candidate cell, kept small so it stays in registers.
    for (var visit = 0; visit < 65536; visit += 1) {
        var found = false;
        var tc_out = t;
        for (var guard = 0; guard < 65536; guard += 1) {
            if t >= t1 {
                break;
            }
            if in_brick {
                if any(cw.cell < lo) || any(cw.cell > hi) {
                    // Left the brick: continue with the brick walk.
                    in_brick = false;
                    t = min(walk_exit(bw), t1);
                    bw = walk_advance(bw);
                    continue;
                }
                tc_out = min(walk_exit(cw), t1);
                if tc_out > t && is_candidate(slot, vec3<u32>(cw.cell)) {
                    found = true;
                    break;
                }
                steps.last_t = -1.0;
                t = tc_out;
                cw = walk_advance(cw);
            } else {
                if any(bw.cell < vec3<i32>(0)) || any(bw.cell > bhi) {
                    t = t1;
                    break;
                }
                let b = vec3<u32>(bw.cell);
                slot = brick_table[b.x + Q.brick_dims.x * (b.y + Q.brick_dims.y * b.z)];
                if (slot & EMPTY) == 0u {
                    in_brick = true;
                    lo = bw.cell * i32(BRICK);
                    hi = min(lo + vec3<i32>(i32(BRICK) - 1), cd - vec3<i32>(1));
                    cw = walk_start(o, d, t, 1.0, lo, hi);
                } else {
                    // Empty: skip the whole cube of empty bricks around this one (its distance k
                    // says every brick within k - 1 is empty), or else one brick.
                    steps.last_t = -1.0;
                    let k = i32(slot & DISTANCE_MASK);
                    let t_step = min(walk_exit(bw), t1);
                    var t_skip = t_step;
                    if k >= 2 {
                        let face = select(bw.cell - vec3<i32>(k - 1), bw.cell + vec3<i32>(k), d > vec3<f32>(0.0));
                        let moving = d != vec3<f32>(0.0);
                        let tt = select(vec3<f32>(BIG), (vec3<f32>(face) * f32(BRICK) - o) / select(vec3<f32>(1.0), d, moving), moving);
                        t_skip = min(min(tt.x, min(tt.y, tt.z)), t1);
                    }
                    if t_skip > t_step {
                        t = t_skip;
                        bw = walk_start(o, d, t, f32(BRICK), vec3<i32>(0), bhi);
                    } else {
                        t = t_step;
                        bw = walk_advance(bw);
                    }
                }
            }
        }
        if !found {
            break;
        }
        // The candidate cell [t, tc_out]: the case analysis (or constant steps).
        cands += 1u;
        let cell = vec3<u32>(cw.cell);
        let samples = cell_samples(slot, cell);
        let base = vec3<f32>(cell);
        if step_mode {
            steps = step_cell(steps, samples, base, o, d, t0, dt, t, tc_out, sign);
            if steps.hit >= 0.0 {
                result = steps.hit;
                break;
            }
        } else {
            let coef = scaled_poly(ray_polynomial(samples, FILTER, o + d * t - base, o + d * tc_out - base), sign);
            evals += 1u;
            let s = root_in_cell(coef);
            if s >= 0.0 {
                result = t + s * (tc_out - t);
                break;
            }
        }
        t = tc_out;
        cw = walk_advance(cw);
    }
    atomicAdd(&counters[1], evals + steps.evals);
    atomicAdd(&counters[2], cands);
    return result;
}

fn cast_pixel(x: u32, y: u32) -> f32 {
    return cast_ray(Q.eye_index.xyz, to_index_vector(ray_dir(x, y)));
}

fn block_centre(b: u32, n: u32) -> u32 {
    return min(3u * b + 1u, n - 1u);
}

const RECAST_GROUP: u32 = 64u;

fn world_point(x: u32, y: u32, t: f32) -> vec3<f32> {
    return Q.eye_world.xyz + ray_dir(x, y) * t;
}

// Cast pixel (x, y) and store its pass-1 result and its world hit point.
fn cast_and_store(x: u32, y: u32) {
    let i = x + Q.image.x * y;
    let t = cast_pixel(x, y);
    hits[i] = t;
    if t >= 0.0 {
        points[i] = vec4<f32>(world_point(x, y, t), 1.0);
    } else {
        points[i] = vec4<f32>(0.0);
    }
}

// The stored point of pixel (xx, yy), as the fill and shade passes read their neighbours:
// w = 1 hit, 0 miss, -1 outside the image.
fn neighbour_point(xx: i32, yy: i32) -> vec4<f32> {
    let inside = xx >= 0 && yy >= 0 && xx < i32(Q.image.x) && yy < i32(Q.image.y);
    let cx = u32(clamp(xx, 0, i32(Q.image.x) - 1));
    let cy = u32(clamp(yy, 0, i32(Q.image.y) - 1));
    let q = points[cx + Q.image.x * cy];
    return vec4<f32>(q.xyz, select(-1.0, select(0.0, 1.0, q.w > 0.0), inside));
}

fn footprint(t: f32) -> f32 {
    return t * Q.misc.z;
}
