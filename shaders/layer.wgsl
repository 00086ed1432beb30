// Pass 3: one translucent label's surface. Dispatched once per layer, over the pixels its grid
// covers, one band of rows at a time: every crossing of the layer's own field in front of the
// pixel's opaque hit, shaded with the label's colour, kept in the pixel's list nearest first
// (pass 4 blends the list). P is the layer's own Params (its field, its colour; the camera and
// image are the frame's), L its LayerParams. CPU twins in src/cpu/composite.rs: pixel_crossings
// (with RayCaster::crossings, src/cpu/pass1.rs), exit_is_interface, nearest_plane_normal.

// Palette index of the map voxel nearest to layer index point p (0 outside the map).
// CPU twin: Translucency::index_at (world point).
fn index_at(p: vec3<f32>) -> u32 {
    let h = vec4<f32>(p, 1.0);
    let m = vec3<f32>(dot(L.to_map_x, h), dot(L.to_map_y, h), dot(L.to_map_z, h));
    let q = floor(m + vec3<f32>(0.5));
    if any(q < vec3<f32>(0.0)) || any(q >= vec3<f32>(L.map_dims)) {
        return 0u;
    }
    let v = vec3<u32>(q);
    let i = v.x + L.map_dims.x * (v.y + L.map_dims.y * v.z);
    return (layer_map[i / 2u] >> ((i & 1u) * 16u)) & 0xffffu;
}

// Whether the layer's exit at h leads into another visible label: the map voxel half a voxel
// outside along the field's outward normal (index space).
fn exit_is_interface(h: HitGradient) -> bool {
    var n = vec3<f32>(0.0);
    if length(h.g) > 0.0 {
        n = normalize(h.g);
    }
    let beyond = index_at(h.p + 0.5 * n);
    return beyond != 0u && beyond != L.label;
}

// The normal of the clipping plane nearest to world point p (a cap's plane).
fn nearest_plane_normal(p: vec3<f32>) -> vec3<f32> {
    var best = vec3<f32>(0.0, 0.0, 1.0);
    var best_d = BIG;
    for (var k = 0u; k < Q.clip_planes; k += 1u) {
        let pl = Q.clip_world[k];
        let dist = abs(dot(pl.xyz, p) - pl.w);
        if dist < best_d {
            best_d = dist;
            best = pl.xyz;
        }
    }
    return best;
}

// Keep the crossing at t with shaded colour `colour` in the pixel's list, nearest first; a
// full list drops the farthest (a crossing as near as one kept goes after it).
fn keep_crossing(list: u32, t: f32, colour: u32) {
    let n = layer_counts[list];
    let base = list * LAYER_CROSSINGS;
    let last = LAYER_CROSSINGS - 1u;
    if n == LAYER_CROSSINGS && bitcast<f32>(layer_entries[LAYER_ENTRY_WORDS * (base + last)]) <= t {
        return;
    }
    var j = min(n, last);
    for (var guard = 0u; guard < LAYER_CROSSINGS; guard += 1u) {
        if j == 0u {
            break;
        }
        let src = LAYER_ENTRY_WORDS * (base + j - 1u);
        if bitcast<f32>(layer_entries[src]) <= t {
            break;
        }
        let dst = src + LAYER_ENTRY_WORDS;
        layer_entries[dst] = layer_entries[src];
        layer_entries[dst + 1u] = layer_entries[src + 1u];
        layer_entries[dst + 2u] = layer_entries[src + 2u];
        j -= 1u;
    }
    let e = LAYER_ENTRY_WORDS * (base + j);
    layer_entries[e] = bitcast<u32>(t);
    layer_entries[e + 1u] = colour;
    layer_entries[e + 2u] = bitcast<u32>(L.alpha);
    layer_counts[list] = min(n + 1u, LAYER_CROSSINGS);
}

// A surface crossing at t along the unit world ray `dir`, kept unless it is an exit into
// another visible label (that interface is drawn as the other label's entry).
fn surface_crossing(list: u32, t: f32, entering: bool, dir: vec3<f32>) {
    let h = hit_gradient(Q.eye_world + dir * t);
    if !entering && exit_is_interface(h) {
        return;
    }
    keep_crossing(list, t, pack_colour(shade(gradient_normal(h, dir), dir, Q.colour)));
}

// Every crossing of the layer's surface along the ray (field index space, t world distance)
// before t_max, in order, at most MAX_CROSSINGS: each candidate cell once, every root in it in
// turn; a search goes on 1e-4 voxel past the last root, and a root the ray only touches is not
// a crossing. CPU twin: RayCaster::crossings with the interface rule of pixel_crossings.
fn pixel_crossings(list: u32, o: vec3<f32>, d: vec3<f32>, dir: vec3<f32>, t_max: f32) {
    atomicAdd(&counters[COUNTER_RAYS], 1u);
    let range = segment(o, d, t_max);
    if range.x > range.y {
        return;
    }
    let t0 = range.x;
    let t1 = range.y;
    var sign = start_sign(o, d, t0);
    var found = 0u;
    if range.z > 0.0 && sign < 0.0 {
        // Entering the kept part through a plane, inside the label: its translucent cap.
        let colour = shade(nearest_plane_normal(Q.eye_world + dir * t0), dir, Q.colour);
        keep_crossing(list, t0, pack_colour(colour));
        found = 1u;
    }
    let nudge = 1e-4 / length(d);
    var t_from = t0;
    var evals = 0u;
    var cands = 0u;
    var w = candidate_walk_start(o, d, t0);
    for (var visit = 0; visit < 65536; visit += 1) {
        if found >= MAX_CROSSINGS {
            break;
        }
        w = next_candidate(w, o, d, t1);
        if !w.found {
            break;
        }
        cands += 1u;
        let cell = vec3<u32>(w.cw.cell);
        let samples = cell_samples(w.slot, cell);
        let base = vec3<f32>(cell);
        var lo = max(w.t, t_from);
        for (var r = 0u; r < MAX_CROSSINGS; r += 1u) {
            if lo >= w.t_out {
                break;
            }
            let coef = scaled_poly(ray_polynomial(samples, FILTER, o + d * lo - base, o + d * w.t_out - base), sign);
            evals += 2u;
            let s = root_in_cell(coef);
            if s < 0.0 {
                break;
            }
            let t = lo + s * (w.t_out - lo);
            t_from = t + nudge;
            let side = select(-1.0, 1.0, interp_gradient(samples, FILTER, o + d * t_from - base).x > 0.0);
            if side != sign {
                surface_crossing(list, t, sign > 0.0, dir);
                found += 1u;
                if found >= MAX_CROSSINGS {
                    break;
                }
                sign = side;
            }
            lo = t_from;
        }
        w = leave_candidate(w);
    }
    atomicAdd(&counters[COUNTER_EVALUATIONS], evals);
    atomicAdd(&counters[COUNTER_CANDIDATES], cands);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    // Through a pool, only the tile's pixels have their bricks resident.
    if id.x >= Q.width || id.y >= Q.height || !in_tile(id.x, id.y) {
        return;
    }
    let i = id.x + Q.width * id.y;
    // The opaque surface stops the ray.
    let p = points[i];
    var t_max = BIG;
    if p.w > 0.0 {
        t_max = length(p.xyz - Q.eye_world);
    }
    let dir = ray_dir(id.x, id.y);
    pixel_crossings(layer_list(id.x, id.y), Q.eye_index, to_index_vector(dir), dir, t_max);
}
