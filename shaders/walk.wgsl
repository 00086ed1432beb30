// Shared by the passes that cast rays: clipping, the brick-then-cell walk, the start sign, the
// stepped and the root-finding cast of one ray, and the per-pixel helpers of the cast and fill
// passes. build.rs prepends common.wgsl, interp.wgsl, this file and surface.wgsl to each stage.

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
        atomicAdd(&counters[COUNTER_EVALUATIONS], 1u);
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
    for (var k = 0u; k < Q.clip_planes; k += 1u) {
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

// The brick-then-cell walk of one ray to its candidate cells, front to back (CPU twin:
// cpu::traverse::CandidateWalk, which walks cells of the dense grid). Between two candidate
// cells it takes cheap steps over bricks and cells, kept small so that they stay in registers.
struct CandidateWalk {
    // The brick walk, and the cell walk inside the current brick.
    bw: Walk,
    cw: Walk,
    in_brick: bool,
    // The current brick's slot and its cells' bounds.
    slot: u32,
    lo: vec3<i32>,
    hi: vec3<i32>,
    // Where the walk is along the ray (world t), and where it leaves the candidate cell found.
    t: f32,
    t_out: f32,
    found: bool,
    // Whether the last next_candidate passed a cell that is not a candidate (the stepped
    // mode's samples do not carry across it).
    skipped: bool,
}

fn candidate_walk_start(o: vec3<f32>, d: vec3<f32>, t0: f32) -> CandidateWalk {
    var w: CandidateWalk;
    w.bw = walk_start(o, d, t0, f32(BRICK), vec3<i32>(0), vec3<i32>(Q.brick_dims) - vec3<i32>(1));
    w.cw = w.bw;
    w.in_brick = false;
    w.slot = EMPTY;
    w.lo = vec3<i32>(0);
    w.hi = vec3<i32>(0);
    w.t = t0;
    w.t_out = t0;
    w.found = false;
    w.skipped = false;
    return w;
}

// Walk on to the next candidate cell before t1: found, the cell w.cw.cell in the brick of
// slot w.slot, entered at w.t and left at w.t_out.
fn next_candidate(w_in: CandidateWalk, o: vec3<f32>, d: vec3<f32>, t1: f32) -> CandidateWalk {
    var w = w_in;
    w.found = false;
    w.skipped = false;
    let cd = vec3<i32>(cell_dims());
    let bhi = vec3<i32>(Q.brick_dims) - vec3<i32>(1);
    for (var guard = 0; guard < 65536; guard += 1) {
        if w.t >= t1 {
            break;
        }
        if w.in_brick {
            if any(w.cw.cell < w.lo) || any(w.cw.cell > w.hi) {
                // Left the brick: continue with the brick walk.
                w.in_brick = false;
                w.t = min(walk_exit(w.bw), t1);
                w.bw = walk_advance(w.bw);
                continue;
            }
            w.t_out = min(walk_exit(w.cw), t1);
            if w.t_out > w.t && is_candidate(w.slot, vec3<u32>(w.cw.cell)) {
                w.found = true;
                break;
            }
            w.skipped = true;
            w.t = w.t_out;
            w.cw = walk_advance(w.cw);
        } else {
            if any(w.bw.cell < vec3<i32>(0)) || any(w.bw.cell > bhi) {
                w.t = t1;
                break;
            }
            let b = vec3<u32>(w.bw.cell);
            w.slot = brick_table[b.x + Q.brick_dims.x * (b.y + Q.brick_dims.y * b.z)];
            if (w.slot & EMPTY) == 0u {
                w.in_brick = true;
                w.lo = w.bw.cell * i32(BRICK);
                w.hi = min(w.lo + vec3<i32>(i32(BRICK) - 1), cd - vec3<i32>(1));
                w.cw = walk_start(o, d, w.t, 1.0, w.lo, w.hi);
            } else {
                // Empty: skip the whole cube of empty bricks around this one (its distance k
                // says every brick within k - 1 is empty), or else one brick.
                w.skipped = true;
                let k = i32(w.slot & DISTANCE_MASK);
                let t_step = min(walk_exit(w.bw), t1);
                var t_skip = t_step;
                if k >= 2 {
                    let face = select(w.bw.cell - vec3<i32>(k - 1), w.bw.cell + vec3<i32>(k), d > vec3<f32>(0.0));
                    let moving = d != vec3<f32>(0.0);
                    let tt = select(vec3<f32>(BIG), (vec3<f32>(face) * f32(BRICK) - o) / select(vec3<f32>(1.0), d, moving), moving);
                    t_skip = min(min(tt.x, min(tt.y, tt.z)), t1);
                }
                if t_skip > t_step {
                    w.t = t_skip;
                    w.bw = walk_start(o, d, w.t, f32(BRICK), vec3<i32>(0), bhi);
                } else {
                    w.t = t_step;
                    w.bw = walk_advance(w.bw);
                }
            }
        }
    }
    return w;
}

// Past the candidate cell next_candidate found.
fn leave_candidate(w_in: CandidateWalk) -> CandidateWalk {
    var w = w_in;
    w.t = w.t_out;
    w.cw = walk_advance(w.cw);
    return w;
}

// The part of the ray inside the field's grid and on the kept side of the clipping planes:
// (t0, t1, 1 when t0 is on a plane else 0), t1 <= t_max; t0 > t1 when nothing is left.
// CPU twin: RayCaster::segment.
fn segment(o: vec3<f32>, d: vec3<f32>, t_max: f32) -> vec3<f32> {
    let boxed = clip_to_box(o, d, vec3<f32>(Q.field_dims - vec3<u32>(1u)));
    if boxed.x > boxed.y {
        return vec3<f32>(1.0, 0.0, 0.0);
    }
    return clip_interval(o, d, boxed.x, min(boxed.y, t_max));
}

// Cast one ray (field index space; t is world distance): the hit's t, or MISS.
// One flat loop in which every iteration is one step, over a brick or over a cell, so that
// neighbouring invocations (SIMD lanes) stay on the same kind of work.
fn cast_ray(o: vec3<f32>, d: vec3<f32>) -> f32 {
    atomicAdd(&counters[COUNTER_RAYS], 1u);
    let range = segment(o, d, BIG);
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
    let dt = Q.step_size / length(d);
    var evals = 0u;
    var cands = 0u;
    var w = candidate_walk_start(o, d, t0);
    var result = MISS;
    // One candidate cell per iteration.
    for (var visit = 0; visit < 65536; visit += 1) {
        w = next_candidate(w, o, d, t1);
        if w.skipped {
            steps.last_t = -1.0;
        }
        if !w.found {
            break;
        }
        // The candidate cell [w.t, w.t_out]: the case analysis (or constant steps).
        cands += 1u;
        let cell = vec3<u32>(w.cw.cell);
        let samples = cell_samples(w.slot, cell);
        let base = vec3<f32>(cell);
        if step_mode {
            steps = step_cell(steps, samples, base, o, d, t0, dt, w.t, w.t_out, sign);
            if steps.hit >= 0.0 {
                result = steps.hit;
                break;
            }
        } else {
            let coef = scaled_poly(ray_polynomial(samples, FILTER, o + d * w.t - base, o + d * w.t_out - base), sign);
            evals += 1u;
            let s = root_in_cell(coef);
            if s >= 0.0 {
                result = w.t + s * (w.t_out - w.t);
                break;
            }
        }
        w = leave_candidate(w);
    }
    atomicAdd(&counters[COUNTER_EVALUATIONS], evals + steps.evals);
    atomicAdd(&counters[COUNTER_CANDIDATES], cands);
    return result;
}

fn cast_pixel(x: u32, y: u32) -> f32 {
    return cast_ray(Q.eye_index, to_index_vector(ray_dir(x, y)));
}

fn block_centre(b: u32, n: u32) -> u32 {
    return min(3u * b + 1u, n - 1u);
}

const RECAST_GROUP: u32 = 64u;

fn world_point(x: u32, y: u32, t: f32) -> vec3<f32> {
    return Q.eye_world + ray_dir(x, y) * t;
}

// Cast pixel (x, y) and store its pass-1 result and its world hit point.
fn cast_and_store(x: u32, y: u32) {
    if !in_tile(x, y) {
        return;
    }
    let i = x + Q.width * y;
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
    let inside = xx >= 0 && yy >= 0 && xx < i32(Q.width) && yy < i32(Q.height);
    let cx = u32(clamp(xx, 0, i32(Q.width) - 1));
    let cy = u32(clamp(yy, 0, i32(Q.height) - 1));
    let q = points[cx + Q.width * cy];
    return vec4<f32>(q.xyz, select(-1.0, select(0.0, 1.0, q.w > 0.0), inside));
}

fn footprint(t: f32) -> f32 {
    return t * Q.footprint;
}
