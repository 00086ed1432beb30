// Pass 2b: cast the pixels the fill pass queued (suspected silhouettes), packed densely.

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    Q = P;
    if id.x >= atomicLoad(&counters[COUNTER_RECASTS]) {
        return;
    }
    let i = recast_list[id.x];
    cast_and_store(i % Q.width, i / Q.width);
}
