//! The stencil reads' twins: the field's bricks read back on the device through `cell_samples`
//! and `brick_value`, in one binding and across four, against the CPU layout's reads.

use super::*;

/// Per case of `cell_twins`: a cell (and one spare float) in; its 64 samples and three
/// `brick_value` reads out.
const CELL_CASE: usize = 4;
const CELL_RESULT: usize = 67;
/// The stencil offsets `cell_twins` reads with `brick_value`.
const BRICK_VALUE_OFFSETS: [[usize; 3]; 3] = [[0, 0, 0], [3, 3, 3], [1, 3, 0]];

/// The field's bricks read back through `cell_samples` and `brick_value` (the stencil reads of
/// every stage) on every cell of every third brick, where stored, of a noisy sphere, against the CPU
/// layout's `cell_samples` (bit for bit: both read the same half floats) and against the field
/// itself (within the half-float rounding).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn the_stencil_reads_match_their_cpu_twin() {
    stencil_reads_match(1);
}

/// The same with the brick values cut into four bindings (`BRICK_PARTS` = 4, as for fields whose
/// bricks outgrow one binding), a quarter of the slots in each: `brick_word` must pick each slot's
/// binding and its place there.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn the_stencil_reads_across_four_bindings_match_their_cpu_twin() {
    stencil_reads_match(MAX_BRICK_PARTS);
}

/// [`the_stencil_reads_match_their_cpu_twin`] with the values in `parts` bindings (1 or
/// [`MAX_BRICK_PARTS`]).
fn stencil_reads_match(parts: usize) {
    let ctx = context();
    let n = 30;
    let mut r = Cases(5);
    let values: Vec<f32> = (0..n * n * n)
        .map(|v| {
            let p = DVec3::new((v % n) as f64, ((v / n) % n) as f64, (v / (n * n)) as f64);
            ((p - DVec3::splat(14.3)).length() - 9.0 + 0.2 * r.uniform(-1.0, 1.0)) as f32
        })
        .collect();
    let field = Field::from_values([n, n, n], &values, DMat4::IDENTITY, FieldKind::Binary);
    let layout = BrickLayout::new(&field);
    let mut params: crate::gpu::params::Params = bytemuck::Zeroable::zeroed();
    params.field_dims = [n as u32; 3];
    params.brick_dims = layout.brick_dims.map(|b| b as u32);
    // Slots per binding: all of them in one, else a quarter (rounded up) in each of four.
    let per = layout.slots().div_ceil(parts);
    params.slots_per_part = per as u32;
    let (spirv, parts_of_values) = if parts == 1 {
        (TWINS_SPIRV, vec![&layout.values[..]])
    } else {
        assert_eq!(parts, MAX_BRICK_PARTS);
        assert!(layout.slots() > 3 * per, "every binding holds slots");
        (
            TWINS_PARTS4_SPIRV,
            layout.values.chunks(per * BRICK_WORDS).collect(),
        )
    };
    assert_eq!(parts_of_values.len(), parts);
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let mut buffers = vec![
        Buffer::with_data(&ctx, "params", bytemuck::bytes_of(&params), usage).expect("params"),
        Buffer::with_data(&ctx, "table", bytemuck::cast_slice(&layout.table), usage)
            .expect("table"),
    ];
    for values in &parts_of_values {
        buffers.push(
            Buffer::with_data(&ctx, "values", bytemuck::cast_slice(values), usage).expect("values"),
        );
    }
    let binding = |name: &str| crate::gpu::shaders::binding_of(name).expect("a binding");
    // With one part the other value bindings are unused; they get the same buffer.
    let part = |k: usize| 2 + k.min(parts - 1);
    let stage_buffers: Vec<(u32, &Buffer)> = [
        ("P", 0),
        ("brick_table", 1),
        ("brick_values", part(0)),
        ("brick_values_1", part(1)),
        ("brick_values_2", part(2)),
        ("brick_values_3", part(3)),
    ]
    .iter()
    .map(|&(name, b)| (binding(name), &buffers[b]))
    .collect();
    let cells_per_axis = (n - 1) as u32;
    let mut cells = Vec::new();
    let [bx, by, _] = layout.brick_dims;
    for (b, &entry) in layout.table.iter().enumerate() {
        if entry & EMPTY != 0 || b % 3 != 0 {
            continue;
        }
        let origin = [b % bx, (b / bx) % by, b / (bx * by)].map(|c| (c * BRICK) as u32);
        for l in 0..BRICK * BRICK * BRICK {
            let c = [
                origin[0] + (l % BRICK) as u32,
                origin[1] + ((l / BRICK) % BRICK) as u32,
                origin[2] + (l / (BRICK * BRICK)) as u32,
            ];
            if c.iter().all(|&x| x < cells_per_axis) {
                cells.push(c);
            }
        }
    }
    assert!(cells.len() > 2000, "{}", cells.len());
    let input: Vec<f32> = cells
        .iter()
        .flat_map(|c| [c[0] as f32, c[1] as f32, c[2] as f32, 0.0])
        .collect();
    let out = run_kernel(
        &ctx,
        c"cell_twins",
        spirv,
        &stage_buffers,
        &input,
        CELL_CASE,
        cells.len() * CELL_RESULT,
    )
    .expect("running cell_twins");
    for (c, got) in cells.iter().zip(out.chunks(CELL_RESULT)) {
        let c = c.map(|x| x as usize);
        let want = layout.cell_samples(c).expect("a stored brick");
        for (i, (&g, &w)) in got[..64].iter().zip(&want).enumerate() {
            assert_eq!(f64::from(g), w, "cell {c:?}, sample {i}");
            let o = [i % 4, (i / 4) % 4, i / 16];
            let v = field.get_clamped(
                c[0] as isize + o[0] as isize - 1,
                c[1] as isize + o[1] as isize - 1,
                c[2] as isize + o[2] as isize - 1,
            );
            // Half floats keep 11 significant bits.
            assert!(
                (f64::from(g) - v).abs() <= v.abs() / 1024.0,
                "cell {c:?}: {g} vs {v}"
            );
        }
        for (&g, o) in got[64..].iter().zip(BRICK_VALUE_OFFSETS) {
            assert_eq!(
                f64::from(g),
                want[o[0] + 4 * o[1] + 16 * o[2]],
                "cell {c:?} {o:?}"
            );
        }
    }
    for b in &mut buffers {
        b.destroy(&ctx);
    }
}
