// Pass 2a: the pixels pass 1 skipped get an object-space interpolation of their neighbours' hit
// points; where an edge is suspected they are queued for the re-cast pass.
// CPU twins: checker_interpolate, coarse_interpolate in src/cpu/pass2.rs.

// Fill outcome: w = 1 point (xyz), w = 0 miss, w = 2 cast.
fn checker_interpolate(x: u32, y: u32, edges: bool) -> vec4<f32> {
    var sum = vec3<f32>(0.0);
    var pts: array<vec3<f32>, 4>;
    var n = 0u;
    var misses = 0u;
    let offs = array<vec2<i32>, 4>(vec2<i32>(1, 0), vec2<i32>(-1, 0), vec2<i32>(0, 1), vec2<i32>(0, -1));
    for (var q = 0; q < 4; q += 1) {
        let xx = i32(x) + offs[q].x;
        let yy = i32(y) + offs[q].y;
        if xx < 0 || yy < 0 || xx >= i32(Q.image.x) || yy >= i32(Q.image.y) {
            continue;
        }
        // The four 4-neighbours were cast by pass 1, which stored their world points.
        let q = points[u32(xx) + Q.image.x * u32(yy)];
        if q.w > 0.0 {
            pts[n] = q.xyz;
            sum += q.xyz;
            n += 1u;
        } else {
            misses += 1u;
        }
    }
    if n == 0u {
        return vec4<f32>(0.0);
    }
    let mean = sum / f32(n);
    if edges {
        let far = Q.misc.y * 2.0 * footprint(length(mean - Q.eye_world.xyz));
        var spread = 0.0;
        for (var a = 0u; a < n; a += 1u) {
            for (var b = 0u; b < n; b += 1u) {
                spread = max(spread, length(pts[a] - pts[b]));
            }
        }
        if misses > 0u || spread > far {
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

fn coarse_interpolate(x: u32, y: u32) -> vec4<f32> {
    let w = Q.image.x;
    let h = Q.image.y;
    let nbx = i32((w + 2u) / 3u);
    let nby = i32((h + 2u) / 3u);
    let fx = (f32(x) - 1.0) / 3.0;
    let fy = (f32(y) - 1.0) / 3.0;
    let bx = i32(floor(fx));
    let by = i32(floor(fy));
    let sx = fx - f32(bx);
    let sy = fy - f32(by);
    var g: array<vec4<f32>, 16>;
    for (var j = 0; j < 4; j += 1) {
        for (var i = 0; i < 4; i += 1) {
            let cx = u32(clamp(bx - 1 + i, 0, nbx - 1));
            let cy = u32(clamp(by - 1 + j, 0, nby - 1));
            let px = block_centre(cx, w);
            let py = block_centre(cy, h);
            // Block centres were cast by pass 1, which stored their world points.
            g[i + 4 * j] = points[px + w * py];
        }
    }
    let inner_hits = u32(g[5].w > 0.0) + u32(g[6].w > 0.0) + u32(g[9].w > 0.0) + u32(g[10].w > 0.0);
    if inner_hits == 0u {
        // All four nearest centres missed: background.
        return vec4<f32>(0.0);
    }
    if inner_hits < 4u {
        return vec4<f32>(0.0, 0.0, 0.0, 2.0);
    }
    let mean = (g[5].xyz + g[6].xyz + g[9].xyz + g[10].xyz) * 0.25;
    let far = Q.misc.y * 3.0 * footprint(length(mean - Q.eye_world.xyz));
    if !(continuous(g[5], g[6], far) && continuous(g[9], g[10], far) && continuous(g[5], g[9], far)
        && continuous(g[6], g[10], far)) {
        return vec4<f32>(0.0, 0.0, 0.0, 2.0);
    }
    var all_close = true;
    for (var j = 0; j < 4; j += 1) {
        for (var i = 0; i < 3; i += 1) {
            all_close = all_close && continuous(g[i + 4 * j], g[i + 1 + 4 * j], far)
                && continuous(g[j + 4 * i], g[j + 4 * (i + 1)], far);
        }
    }
    if all_close {
        let wx = catmull_rom(sx);
        let wy = catmull_rom(sy);
        var p = vec3<f32>(0.0);
        for (var j = 0; j < 4; j += 1) {
            for (var i = 0; i < 4; i += 1) {
                p += g[i + 4 * j].xyz * (wx[i] * wy[j]);
            }
        }
        return vec4<f32>(p, 1.0);
    }
    let top = mix(g[5].xyz, g[6].xyz, sx);
    let bottom = mix(g[9].xyz, g[10].xyz, sx);
    return vec4<f32>(mix(top, bottom, sy), 1.0);
}

fn continuous(a: vec4<f32>, b: vec4<f32>, far: f32) -> bool {
    return a.w > 0.0 && b.w > 0.0 && length(a.xyz - b.xyz) <= far;
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    if id.x >= Q.image.x || id.y >= Q.image.y {
        return;
    }
    let i = id.x + Q.image.x * id.y;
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
        let tt = dot(fill.xyz - Q.eye_world.xyz, d);
        points[i] = vec4<f32>(Q.eye_world.xyz + d * tt, 1.0);
    } else if fill.w == 0.0 {
        points[i] = vec4<f32>(0.0);
    } else {
        // A suspected edge: queue the pixel for the re-cast pass.
        let k = atomicAdd(&counters[3], 1u);
        recast_list[k] = i;
        atomicMax(&recast_groups[0], k / RECAST_GROUP + 1u);
    }
}
