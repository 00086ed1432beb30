// The surface at a hit, shared by the shade pass and the translucent layers: the interpolant's
// gradient there, the gradient normal, Phong shading and RGBA8 packing. CPU twins:
// gradient_normal in src/cpu/pass2.rs, shade in src/render/shading.rs.

// The interpolant's gradient at a hit, found once for the normal and the label.
struct HitGradient {
    // The hit in field index coordinates, its cell and the cell's slot (EMPTY: not stored).
    p: vec3<f32>,
    cell: vec3<u32>,
    slot: u32,
    // Index-space gradient (zero when the brick is not stored) and the interpolant's value
    // (when not stored: -1 in a brick inside the mask, 1 outside).
    g: vec3<f32>,
    value: f32,
}

fn hit_gradient(p_world: vec3<f32>) -> HitGradient {
    var h: HitGradient;
    h.p = to_index_point(p_world);
    h.cell = vec3<u32>(clamp(vec3<i32>(floor(h.p)), vec3<i32>(0), vec3<i32>(cell_dims()) - vec3<i32>(1)));
    h.slot = brick_slot(h.cell);
    h.g = vec3<f32>(0.0);
    h.value = select(1.0, -1.0, (h.slot & INSIDE) != 0u);
    if (h.slot & EMPTY) == 0u {
        atomicAdd(&counters[COUNTER_EVALUATIONS], 1u);
        let vg = interp_gradient(cell_samples(h.slot, h.cell), FILTER, h.p - vec3<f32>(h.cell));
        h.g = vg.yzw;
        h.value = vg.x;
    }
    return h;
}

fn gradient_normal(h: HitGradient, dir: vec3<f32>) -> vec3<f32> {
    // World normal = (world->index linear)ᵀ · index gradient.
    let g = h.g;
    let n = vec3<f32>(dot(Q.w2i_x, g), dot(Q.w2i_y, g), dot(Q.w2i_z, g));
    if (h.slot & EMPTY) != 0u || length(n) == 0.0 {
        return -dir;
    }
    return normalize(n);
}

fn pack_colour(c: vec3<f32>) -> u32 {
    let q = vec3<u32>(round(clamp(c, vec3<f32>(0.0), vec3<f32>(1.0)) * 255.0));
    return q.x | (q.y << 8u) | (q.z << 16u) | (255u << 24u);
}

fn shade(n_in: vec3<f32>, dir: vec3<f32>, base: vec3<f32>) -> vec3<f32> {
    let v = -dir;
    let n = select(n_in, -n_in, dot(n_in, v) < 0.0);
    var l = v;
    if Q.headlight == 0u {
        l = normalize(Q.light_dir);
    }
    let diff = max(dot(n, l), 0.0);
    let r = 2.0 * dot(n, l) * n - l;
    var spec = 0.0;
    if diff > 0.0 {
        spec = pow(max(dot(r, v), 0.0), Q.shininess);
    }
    return base * (Q.ambient + Q.diffuse * diff) + vec3<f32>(Q.specular * spec);
}
