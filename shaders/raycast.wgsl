// Pass 1: the pixels the mode casts.

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= P.image.x || id.y >= P.image.y {
        return;
    }
    let i = id.x + P.image.x * id.y;
    if cast_first(P.image.z, id.x, id.y) {
        hits[i] = cast_pixel(id.x, id.y);
    } else {
        hits[i] = NOT_CAST;
    }
}
