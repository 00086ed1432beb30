// Pass 2c: normals (image-space or gradient), labels and Phong shading (the gradient, the
// gradient normal and the shading itself in surface.wgsl).
// CPU twins: image_space_normal, hit_label in src/cpu/pass2.rs; label_rule in
// src/field/labels.rs.

// Labels (LABELS): per stored brick the palette indices of its APRON³ voxels, Q.label_bits
// (8 or 16) bits each, packed into u32s (src/field/gpu_layout.rs, LabelBricks); and the colour
// of each palette index (index 0: a hit with no selected voxel around it). The slots are cut into
// bindings as the brick values are (BRICK_PARTS, Q.slots_per_part): a label slot is at most 666
// words against a value slot's 968, so each part fits where its values' part does.
@group(0) @binding(11) var<storage, read> label_bricks: array<u32>;
@group(0) @binding(16) var<storage, read> label_bricks_1: array<u32>;
@group(0) @binding(17) var<storage, read> label_bricks_2: array<u32>;
@group(0) @binding(18) var<storage, read> label_bricks_3: array<u32>;
@group(0) @binding(12) var<storage, read> palette: array<vec4<f32>>;

// Word `w` of a slot's label brick (`words` per slot), from the binding that holds the slot.
fn label_word(slot: u32, words: u32, w: u32) -> u32 {
    if BRICK_PARTS == 1u {
        return label_bricks[slot * words + w];
    }
    let per = Q.slots_per_part;
    let i = (slot % per) * words + w;
    switch slot / per {
        case 0u: { return label_bricks[i]; }
        case 1u: { return label_bricks_1[i]; }
        case 2u: { return label_bricks_2[i]; }
        default: { return label_bricks_3[i]; }
    }
}

// Palette index of voxel v read from the brick of `cell` (0 beyond its apron).
// CPU twin: LabelBricks::label_from_cell.
fn brick_label(slot: u32, cell: vec3<u32>, v: vec3<i32>) -> u32 {
    let d = v - vec3<i32>(cell - cell % BRICK) + vec3<i32>(1);
    if any(d < vec3<i32>(0)) || any(d >= vec3<i32>(i32(APRON))) {
        return 0u;
    }
    let q = u32(d.x) + APRON * (u32(d.y) + APRON * u32(d.z));
    let bits = Q.label_bits;
    let per_word = 32u / bits;
    let words = (APRON_VOXELS * bits + 31u) / 32u;
    let w = label_word(slot, words, q / per_word);
    return (w >> ((q % per_word) * bits)) & ((1u << bits) - 1u);
}

// The label rule at a hit with index-space outward normal n: the voxel nearest to
// q = p - n/2, else the nearest selected of the 8 around q.
fn hit_label(h: HitGradient, n: vec3<f32>) -> u32 {
    if (h.slot & EMPTY) != 0u {
        return 0u;
    }
    let slot = h.slot;
    let cell = h.cell;
    let p = h.p;
    let q = p - 0.5 * n;
    let nearest = brick_label(slot, cell, vec3<i32>(floor(q + vec3<f32>(0.5))));
    if nearest != 0u {
        return nearest;
    }
    let b = vec3<i32>(floor(q));
    var best_d = 1e30;
    var best = 0u;
    for (var c = 0u; c < 8u; c += 1u) {
        let v = b + vec3<i32>(i32(c & 1u), i32((c >> 1u) & 1u), i32(c >> 2u));
        let l = brick_label(slot, cell, v);
        if l != 0u {
            let dv = vec3<f32>(v) - q;
            let d = dot(dv, dv);
            if d < best_d {
                best_d = d;
                best = l;
            }
        }
    }
    return best;
}

// The offset from p0 to the stored point of pixel (xx, yy), w = 1 when it is a usable
// neighbour (a hit, not too near, not too far), else w = 0.
fn neighbour_offset(xx: i32, yy: i32, p0: vec3<f32>, near: f32, far: f32) -> vec4<f32> {
    let p = neighbour_point(xx, yy);
    let l = length(p.xyz - p0);
    return vec4<f32>(p.xyz - p0, select(0.0, 1.0, p.w > 0.0 && l > near && l < far));
}

// The cross product of two neighbour offsets, turned toward the viewer, when both are usable
// and not nearly parallel; else zero.
fn corner_normal(a: vec4<f32>, b: vec4<f32>, dir: vec3<f32>) -> vec3<f32> {
    let c = cross(a.xyz, b.xyz);
    if a.w > 0.0 && b.w > 0.0 && length(c) > 0.17 * length(a.xyz) * length(b.xyz) {
        let cn = normalize(c);
        return select(cn, -cn, dot(cn, dir) > 0.0);
    }
    return vec3<f32>(0.0);
}

// The clipping plane a hit at world point p is the cap of (-1: none): the field there below
// -CAP_DEPTH and p within `tolerance` of the plane. CPU twin: render::cap_plane.
fn cap_plane(p: vec3<f32>, value: f32, tolerance: f32) -> i32 {
    if value >= -CAP_DEPTH {
        return -1;
    }
    var best = -1;
    var best_d = tolerance;
    for (var k = 0u; k < Q.clip_planes; k += 1u) {
        let pl = Q.clip_world[k];
        let dist = abs(dot(pl.xyz, p) - pl.w);
        if dist <= best_d {
            best_d = dist;
            best = i32(k);
        }
    }
    return best;
}

// Written without arrays or loops over the neighbours (lavapipe runs those per lane).
fn image_space_normal(x: u32, y: u32, dir: vec3<f32>, fp: f32) -> vec3<f32> {
    let p0 = points[x + Q.width * y].xyz;
    let far = Q.edge_factor * fp;
    let near = 1e-3 * fp;
    // Right, up (y - 1), left, down, in the order the corners pair them.
    let n0 = neighbour_offset(i32(x) + 1, i32(y), p0, near, far);
    let n1 = neighbour_offset(i32(x), i32(y) - 1, p0, near, far);
    let n2 = neighbour_offset(i32(x) - 1, i32(y), p0, near, far);
    let n3 = neighbour_offset(i32(x), i32(y) + 1, p0, near, far);
    let sum = corner_normal(n0, n1, dir) + corner_normal(n1, n2, dir) + corner_normal(n2, n3, dir)
        + corner_normal(n3, n0, dir);
    if length(sum) > 1e-12 {
        return normalize(sum);
    }
    return vec3<f32>(0.0);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    if id.x >= Q.width || id.y >= Q.height || !in_tile(id.x, id.y) {
        return;
    }
    let i = id.x + Q.width * id.y;
    let p = points[i];
    if p.w == 0.0 {
        normals[i] = vec4<f32>(0.0);
        rgba[i] = pack_colour(Q.background);
        return;
    }
    let dir = ray_dir(id.x, id.y);
    var n = vec3<f32>(0.0);
    if NORMALS == NORMALS_IMAGE {
        n = image_space_normal(id.x, id.y, dir, footprint(length(p.xyz - Q.eye_world)));
    }
    // The gradient once, for the normal (gradient normals, or image-space ones that found no
    // usable neighbours) and for the label.
    var h: HitGradient;
    h.slot = EMPTY;
    let clipped = Q.clip_planes > 0u;
    if LABELS || clipped || length(n) == 0.0 {
        h = hit_gradient(p.xyz);
    }
    var cap = -1;
    if clipped {
        let fp = footprint(length(p.xyz - Q.eye_world));
        cap = cap_plane(p.xyz, h.value, CAP_TOLERANCE * fp);
    }
    // The label rule's outward normal: the gradient's, or for a cap half a voxel further
    // along the ray.
    var label_n = vec3<f32>(0.0);
    if length(h.g) > 0.0 {
        label_n = normalize(h.g);
    }
    if cap >= 0 {
        n = Q.clip_world[cap].xyz;
        label_n = -normalize(to_index_vector(dir));
    } else if length(n) == 0.0 {
        n = gradient_normal(h, dir);
    }
    var base = Q.colour;
    var label = 0u;
    if LABELS {
        label = hit_label(h, label_n);
        base = palette[label].xyz;
    }
    // w: the palette index, read back as the pixel's label.
    normals[i] = vec4<f32>(n, f32(label));
    rgba[i] = pack_colour(shade(n, dir, base));
}
