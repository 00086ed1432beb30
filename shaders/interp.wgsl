// Shared by the passes that evaluate the field: the interpolants as polynomials along a ray and
// root finding. build.rs prepends common.wgsl, this file, walk.wgsl and surface.wgsl to each stage; a function
// with a CPU twin has its name (see common.wgsl).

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
