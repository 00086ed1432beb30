// Pass 4: each pixel's list of translucent crossings (pass 3), nearest first, blended front to
// back over the opaque frame's colour: C = Σ Tᵢ αᵢ cᵢ + T c_behind, Tᵢ = Π_{j<i} (1 − αⱼ).
// Dispatched over one band of rows at a time. CPU twin: blend in src/cpu/composite.rs.

fn blend(list: u32, behind: u32) -> u32 {
    var colour = vec3<f32>(0.0);
    var transmitted = 1.0;
    let n = min(layer_counts[list], LAYER_CROSSINGS);
    for (var k = 0u; k < n; k += 1u) {
        let e = LAYER_ENTRY_WORDS * (list * LAYER_CROSSINGS + k);
        let alpha = bitcast<f32>(layer_entries[e + 2u]);
        colour += transmitted * alpha * unpack4x8unorm(layer_entries[e + 1u]).xyz;
        transmitted *= 1.0 - alpha;
    }
    colour += transmitted * unpack4x8unorm(behind).xyz;
    return pack_colour(colour);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    if id.x >= Q.width || id.y >= Q.height {
        return;
    }
    let i = id.x + Q.width * id.y;
    rgba[i] = blend(layer_list(id.x, id.y), rgba[i]);
}
