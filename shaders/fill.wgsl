// Pass 2a: the pixels pass 1 skipped get an object-space interpolation of their neighbours' hit
// points; where an edge is suspected they are queued for the re-cast pass.
// CPU twins: checker_interpolate, coarse_interpolate in src/cpu/pass2.rs.

// Written without dynamically indexed arrays or loops over neighbours: lavapipe runs those as
// per-lane loops. Fill outcome: w = 1 point (xyz), w = 0 miss, w = 2 cast.

// Distance between two neighbours when both hit, else 0.
fn hit_distance(a: vec4<f32>, b: vec4<f32>) -> f32 {
    return select(0.0, length(a.xyz - b.xyz), a.w > 0.0 && b.w > 0.0);
}

fn checker_interpolate(x: u32, y: u32, edges: bool) -> vec4<f32> {
    // The four 4-neighbours were cast by pass 1, which stored their world points.
    let a = neighbour_point(i32(x) + 1, i32(y));
    let b = neighbour_point(i32(x) - 1, i32(y));
    let c = neighbour_point(i32(x), i32(y) + 1);
    let d = neighbour_point(i32(x), i32(y) - 1);
    let hit = vec4<f32>(vec4<bool>(a.w > 0.0, b.w > 0.0, c.w > 0.0, d.w > 0.0));
    let miss = vec4<f32>(vec4<bool>(a.w == 0.0, b.w == 0.0, c.w == 0.0, d.w == 0.0));
    let n = dot(hit, vec4<f32>(1.0));
    let misses = dot(miss, vec4<f32>(1.0));
    if n == 0.0 {
        return vec4<f32>(0.0);
    }
    let mean = (a.xyz * hit.x + b.xyz * hit.y + c.xyz * hit.z + d.xyz * hit.w) / n;
    if edges {
        let far = Q.edge_factor * 2.0 * footprint(length(mean - Q.eye_world));
        let spread = max(max(max(hit_distance(a, b), hit_distance(a, c)), max(hit_distance(a, d), hit_distance(b, c))),
                         max(hit_distance(b, d), hit_distance(c, d)));
        if misses > 0.0 || spread > far {
            return vec4<f32>(0.0, 0.0, 0.0, 2.0);
        }
    } else if misses > n {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(mean, 1.0);
}

fn catmull_rom(s: f32) -> vec4<f32> {
    let s2 = s * s;
    let s3 = s2 * s;
    return 0.5 * vec4<f32>(-s3 + 2.0 * s2 - s, 3.0 * s3 - 5.0 * s2 + 2.0, -3.0 * s3 + 4.0 * s2 + s, s3 - s2);
}

// Pass 1's stored point of the block centre at block column px, row py (pixel coordinates).
fn centre_point(px: u32, py: u32) -> vec4<f32> {
    return points[px + Q.width * py];
}

fn continuous(a: vec4<f32>, b: vec4<f32>, far: f32) -> bool {
    return a.w > 0.0 && b.w > 0.0 && length(a.xyz - b.xyz) <= far;
}

// The four points of a row (or column) continuous, pairwise neighbours.
fn continuous_line(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: vec4<f32>, far: f32) -> bool {
    return continuous(a, b, far) && continuous(b, c, far) && continuous(c, d, far);
}

fn weighted_row(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: vec4<f32>, w: vec4<f32>) -> vec3<f32> {
    return a.xyz * w.x + b.xyz * w.y + c.xyz * w.z + d.xyz * w.w;
}

fn coarse_interpolate(x: u32, y: u32) -> vec4<f32> {
    let w = Q.width;
    let h = Q.height;
    let nbx = i32((w + 2u) / 3u);
    let nby = i32((h + 2u) / 3u);
    let fx = (f32(x) - 1.0) / 3.0;
    let fy = (f32(y) - 1.0) / 3.0;
    let bx = i32(floor(fx));
    let by = i32(floor(fy));
    let sx = fx - f32(bx);
    let sy = fy - f32(by);
    // Pixel columns and rows of the 4×4 block centres around the pixel (clamped to the image).
    let cx = vec4<u32>(clamp(vec4<i32>(bx) + vec4<i32>(-1, 0, 1, 2), vec4<i32>(0), vec4<i32>(nbx - 1)));
    let cy = vec4<u32>(clamp(vec4<i32>(by) + vec4<i32>(-1, 0, 1, 2), vec4<i32>(0), vec4<i32>(nby - 1)));
    let px = min(3u * cx + vec4<u32>(1u), vec4<u32>(w - 1u));
    let py = min(3u * cy + vec4<u32>(1u), vec4<u32>(h - 1u));
    // g{i}{j}: centre i along x, j along y. Block centres were cast by pass 1. The four nearest
    // first: most pixels stop at them (background, or an edge to re-cast), and lanes that have
    // stopped skip the other twelve loads.
    let g11 = centre_point(px.y, py.y);
    let g21 = centre_point(px.z, py.y);
    let g12 = centre_point(px.y, py.z);
    let g22 = centre_point(px.z, py.z);
    let inner_hits = u32(g11.w > 0.0) + u32(g21.w > 0.0) + u32(g12.w > 0.0) + u32(g22.w > 0.0);
    if inner_hits == 0u {
        // All four nearest centres missed: background.
        return vec4<f32>(0.0);
    }
    if inner_hits < 4u {
        return vec4<f32>(0.0, 0.0, 0.0, 2.0);
    }
    let mean = (g11.xyz + g21.xyz + g12.xyz + g22.xyz) * 0.25;
    let far = Q.edge_factor * 3.0 * footprint(length(mean - Q.eye_world));
    if !(continuous(g11, g21, far) && continuous(g12, g22, far) && continuous(g11, g12, far)
        && continuous(g21, g22, far)) {
        return vec4<f32>(0.0, 0.0, 0.0, 2.0);
    }
    let g00 = centre_point(px.x, py.x);
    let g10 = centre_point(px.y, py.x);
    let g20 = centre_point(px.z, py.x);
    let g30 = centre_point(px.w, py.x);
    let g01 = centre_point(px.x, py.y);
    let g31 = centre_point(px.w, py.y);
    let g02 = centre_point(px.x, py.z);
    let g32 = centre_point(px.w, py.z);
    let g03 = centre_point(px.x, py.w);
    let g13 = centre_point(px.y, py.w);
    let g23 = centre_point(px.z, py.w);
    let g33 = centre_point(px.w, py.w);
    let all_close = continuous_line(g00, g10, g20, g30, far) && continuous_line(g01, g11, g21, g31, far)
        && continuous_line(g02, g12, g22, g32, far) && continuous_line(g03, g13, g23, g33, far)
        && continuous_line(g00, g01, g02, g03, far) && continuous_line(g10, g11, g12, g13, far)
        && continuous_line(g20, g21, g22, g23, far) && continuous_line(g30, g31, g32, g33, far);
    if all_close {
        let wx = catmull_rom(sx);
        let wy = catmull_rom(sy);
        let p = weighted_row(g00, g10, g20, g30, wx) * wy.x + weighted_row(g01, g11, g21, g31, wx) * wy.y
            + weighted_row(g02, g12, g22, g32, wx) * wy.z + weighted_row(g03, g13, g23, g33, wx) * wy.w;
        return vec4<f32>(p, 1.0);
    }
    let top = mix(g11.xyz, g21.xyz, sx);
    let bottom = mix(g12.xyz, g22.xyz, sx);
    return vec4<f32>(mix(top, bottom, sy), 1.0);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    if id.x >= Q.width || id.y >= Q.height || !in_tile(id.x, id.y) {
        return;
    }
    let i = id.x + Q.width * id.y;
    if hits[i] != NOT_CAST {
        return;
    }
    var fill: vec4<f32>;
    if MODE == MODE_COARSE3 {
        fill = coarse_interpolate(id.x, id.y);
    } else {
        fill = checker_interpolate(id.x, id.y, MODE == MODE_HIT_INTERP_EDGES);
    }
    if fill.w == 1.0 {
        // Onto this pixel's own ray.
        let d = ray_dir(id.x, id.y);
        let tt = dot(fill.xyz - Q.eye_world, d);
        points[i] = vec4<f32>(Q.eye_world + d * tt, 1.0);
    } else if fill.w == 0.0 {
        points[i] = vec4<f32>(0.0);
    } else {
        // A suspected edge: queue the pixel for the re-cast pass.
        let k = atomicAdd(&counters[COUNTER_RECASTS], 1u);
        recast_list[k] = i;
        atomicMax(&recast_groups[0], k / RECAST_GROUP + 1u);
    }
}
