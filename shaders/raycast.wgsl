// Pass 1: the pixels the mode casts. The dispatch covers only those pixels (every pixel; every
// other pixel of each row, alternating by row; or the 3×3 block centres), so neighbouring
// invocations do the same kind of work. The rest stay NOT_CAST (the buffer is cleared so).

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    let mode = MODE;
    var x = id.x;
    var y = id.y;
    if mode == MODE_HIT_INTERP || mode == MODE_HIT_INTERP_EDGES {
        x = 2u * id.x + (id.y & 1u);
    } else if mode == MODE_COARSE3 {
        if id.x >= (Q.width + 2u) / 3u || id.y >= (Q.height + 2u) / 3u {
            return;
        }
        x = block_centre(id.x, Q.width);
        y = block_centre(id.y, Q.height);
    }
    if x >= Q.width || y >= Q.height {
        return;
    }
    cast_and_store(x, y);
}
