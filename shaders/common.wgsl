// Shared by every pass: parameters, bindings, constants, the camera and field access (the
// interpolants and root finding are in interp.wgsl, the traversal in walk.wgsl). A function with a
// CPU twin has its name (src/cpu, src/interp, src/field, src/render); src/gpu/twin_list.rs lists
// every shader function as a twin (with the file of the twin, where both run on the same cases
// and what differs on purpose) or as GPU-only, with why. build.rs prepends common.wgsl, interp.wgsl, walk.wgsl and surface.wgsl to each
// stage.

// Every member is named and used: each vec3 shares its 16-byte row with a scalar (WGSL aligns
// a vec3 to 16 bytes). The mode, filter, normals and labels are pipeline constants, not
// parameters. src/gpu/params.rs mirrors it, pinned against naga's layout.
struct Params {
    // The eye in world and field index space; the camera basis in world space, right and up
    // pre-scaled by tan(fov/2)·aspect and tan(fov/2).
    eye_world: vec3<f32>,
    // Sample spacing of the stepped mode (voxels).
    step_size: f32,
    eye_index: vec3<f32>,
    // The fill pass's edge test: a neighbour's hit farther than this many footprints is an edge.
    edge_factor: f32,
    cam_fwd: vec3<f32>,
    // A pixel's footprint per unit of t (world).
    footprint: f32,
    cam_right: vec3<f32>,
    // 1: the light comes from the eye; 0: from light_dir.
    headlight: u32,
    cam_up: vec3<f32>,
    // Phong material: ambient, diffuse, specular weights and the shininess exponent.
    ambient: f32,
    // Columns of the world -> field-index linear map.
    w2i_x: vec3<f32>,
    diffuse: f32,
    w2i_y: vec3<f32>,
    specular: f32,
    w2i_z: vec3<f32>,
    shininess: f32,
    // Field voxels (padded) and bricks per axis; the image in pixels.
    field_dims: vec3<u32>,
    width: u32,
    brick_dims: vec3<u32>,
    height: u32,
    // The fixed light's direction (world), towards the light.
    light_dir: vec3<f32>,
    // How many of the clipping planes below are in use.
    clip_planes: u32,
    colour: vec3<f32>,
    // Slots per brick-value binding (BRICK_PARTS > 1).
    slots_per_part: u32,
    background: vec3<f32>,
    // Bits per label index in the label bricks (8 or 16).
    label_bits: u32,
    // Clipping planes (clip_planes of them), keeping n·p <= w: in field index space (n not unit)
    // and in world space (n unit, pointing out of the kept side).
    clip_index: array<vec4<f32>, 6>,
    clip_world: array<vec4<f32>, 6>,
    // The pixels (x0, y0, x1, y1, exclusive) the passes draw: the whole image, or one tile when
    // the bricks go through a pool (src/gpu/tiles.rs).
    tile: vec4<u32>,
}

// A storage buffer, not a uniform: lavapipe would inline uniform values and compile a shader
// variant for every frame's parameters (see src/gpu/params.rs).
@group(0) @binding(0) var<storage, read> P: Params;
// Each entry point copies P here first: lavapipe runs every storage-buffer load as a loop over
// the SIMD lanes, so P is read once per invocation rather than at every use.
var<private> Q: Params;
// Per brick: its slot in the pool, or EMPTY (| INSIDE) | the chessboard distance in bricks to the
// nearest stored brick, when it holds no candidate cell.
@group(0) @binding(1) var<storage, read> brick_table: array<u32>;
// Per slot: the APRON³ field values around the brick's cells (voxels -1 ..= BRICK + 1) as half
// floats, two per word; each x row two vec4<u32> halves, values 0..=7 and values 4..=11, so that
// any stencil row lies in one of them (src/field/gpu_layout.rs).
// A device binds at most maxStorageBufferRange bytes per binding: beyond that the slots are cut
// into BRICK_PARTS parts of Q.slots_per_part slots each, parts 1.. in brick_values_1..3 (bound to a
// placeholder when unused).
@group(0) @binding(2) var<storage, read> brick_values: array<vec4<u32>>;
@group(0) @binding(13) var<storage, read> brick_values_1: array<vec4<u32>>;
@group(0) @binding(14) var<storage, read> brick_values_2: array<vec4<u32>>;
@group(0) @binding(15) var<storage, read> brick_values_3: array<vec4<u32>>;
// Per slot: BRICK³ candidate bits (the paper's rule: corner signs differ).
@group(0) @binding(3) var<storage, read> brick_cells: array<u32>;
// Per pixel after pass 1: t ≥ 0 hit, MISS, or NOT_CAST.
@group(0) @binding(4) var<storage, read_write> hits: array<f32>;
// Per pixel after the fill pass: world hit point, w = 1 hit / 0 miss.
@group(0) @binding(5) var<storage, read_write> points: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> normals: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> rgba: array<u32>;
// The frame's counters, indexed by COUNTER_* below.
@group(0) @binding(8) var<storage, read_write> counters: array<atomic<u32>>;
// Pixels the fill pass found on suspected edges, cast by the re-cast pass.
@group(0) @binding(9) var<storage, read_write> recast_list: array<u32>;
// Workgroup counts of the re-cast dispatch (x, 1, 1), raised by the fill pass.
@group(0) @binding(10) var<storage, read_write> recast_groups: array<atomic<u32>>;

// Translucent labels (passes 3 and 4; src/gpu/renderer/layers.rs). Each layer's own parameters:
// its field index space → the label map's index space (rows of the affine), the map's size,
// the layer's palette index in the map, its opacity, and the rows of pixels per band of the
// crossing lists. src/gpu/params.rs mirrors it (LayerParams), pinned against naga's layout.
struct LayerParams {
    to_map_x: vec4<f32>,
    to_map_y: vec4<f32>,
    to_map_z: vec4<f32>,
    map_dims: vec3<u32>,
    label: u32,
    alpha: f32,
    band_rows: u32,
}
@group(0) @binding(19) var<storage, read> L: LayerParams;
// Every visible label's palette index per map voxel, two 16-bit indices per word.
@group(0) @binding(20) var<storage, read> layer_map: array<u32>;
// Per pixel of the band: how many crossings its list holds, and the list, nearest first:
// LAYER_CROSSINGS entries of LAYER_ENTRY_WORDS words (t, the shaded RGBA8, the opacity).
@group(0) @binding(21) var<storage, read_write> layer_counts: array<u32>;
@group(0) @binding(22) var<storage, read_write> layer_entries: array<u32>;

// Pinned to src/field/gpu_layout.rs by a test.
const BRICK: u32 = 8u;
const APRON: u32 = 11u;
const ROW_WORDS: u32 = 8u;
const BRICK_WORDS: u32 = 968u;
const APRON_VOXELS: u32 = 1331u;
const BRICK_BITS_WORDS: u32 = 16u;
const EMPTY: u32 = 0x80000000u;
const INSIDE: u32 = 0x40000000u;
const DISTANCE_MASK: u32 = 0xffu;
const MISS: f32 = -1.0;
// A hit deeper than this inside (voxels) is a clipping cap, not the surface (render::CAP_DEPTH).
const CAP_DEPTH: f32 = 0.02;
// How far from a plane a cap may be, in pixel footprints (render::CAP_TOLERANCE).
const CAP_TOLERANCE: f32 = 0.5;
const NOT_CAST: f32 = -2.0;
const MODE_STEP: u32 = 0u;
const MODE_FULL: u32 = 1u;
const MODE_HIT_INTERP: u32 = 2u;
const MODE_HIT_INTERP_EDGES: u32 = 3u;
const MODE_COARSE3: u32 = 4u;
const FILTER_TRICUBIC: u32 = 0u;
const FILTER_TRILINEAR: u32 = 1u;
const NORMALS_IMAGE: u32 = 0u;
const NORMALS_GRADIENT: u32 = 1u;
// The counters (src/gpu/shaders.rs's COUNTERS; pinned by a test there).
const COUNTER_RAYS: u32 = 0u;
const COUNTER_EVALUATIONS: u32 = 1u;
const COUNTER_CANDIDATES: u32 = 2u;
const COUNTER_RECASTS: u32 = 3u;
const INV_PHI: f32 = 0.618034;
// A pixel's list of translucent crossings: the nearest this many (src/cpu/composite.rs's
// LAYER_CROSSINGS), of this many words each; a layer's own crossings on one ray: at most
// MAX_CROSSINGS (src/cpu/pass1.rs). Pinned by a test in src/gpu/shaders.rs.
const LAYER_CROSSINGS: u32 = 32u;
const LAYER_ENTRY_WORDS: u32 = 3u;
const MAX_CROSSINGS: u32 = 16u;

// Pipeline constants: build.rs compiles each stage once per combination it uses, so that the
// driver drops the paths not taken (lavapipe would otherwise run every branch, masked).
// MODE: MODE_* above; FILTER: FILTER_*; NORMALS: NORMALS_*; LABELS: colour hits by label
// (src/gpu/shaders.rs's mode_code, filter_code and normals_code; pinned by a test there).
override MODE: u32 = MODE_FULL;
override FILTER: u32 = FILTER_TRICUBIC;
override NORMALS: u32 = NORMALS_GRADIENT;
override LABELS: bool = false;
// BRICK_PARTS: 1 (every slot in brick_values) or 4 (see the bindings above).
override BRICK_PARTS: u32 = 1u;

// ---- camera -------------------------------------------------------------------------------

// Is pixel (x, y) in the tile the passes draw?
fn in_tile(x: u32, y: u32) -> bool {
    return x >= Q.tile.x && y >= Q.tile.y && x < Q.tile.z && y < Q.tile.w;
}

fn ray_dir(x: u32, y: u32) -> vec3<f32> {
    let w = f32(Q.width);
    let h = f32(Q.height);
    let sx = 2.0 * (f32(x) + 0.5) / w - 1.0;
    let sy = 1.0 - 2.0 * (f32(y) + 0.5) / h;
    return normalize(Q.cam_fwd + Q.cam_right * sx + Q.cam_up * sy);
}

// The crossing list of pixel (x, y) of the current band.
fn layer_list(x: u32, y: u32) -> u32 {
    return x + Q.width * (y % L.band_rows);
}

fn to_index_vector(v: vec3<f32>) -> vec3<f32> {
    return Q.w2i_x * v.x + Q.w2i_y * v.y + Q.w2i_z * v.z;
}

fn to_index_point(p: vec3<f32>) -> vec3<f32> {
    return Q.eye_index + to_index_vector(p - Q.eye_world);
}

// ---- field access -------------------------------------------------------------------------

fn cell_dims() -> vec3<u32> {
    return Q.field_dims - vec3<u32>(1u);
}

fn brick_slot(cell: vec3<u32>) -> u32 {
    let b = cell / BRICK;
    return brick_table[b.x + Q.brick_dims.x * (b.y + Q.brick_dims.y * b.z)];
}

fn is_candidate(slot: u32, cell: vec3<u32>) -> bool {
    let l = cell % BRICK;
    let n = l.x + BRICK * (l.y + BRICK * l.z);
    return (brick_cells[slot * BRICK_BITS_WORDS + (n >> 5u)] & (1u << (n & 31u))) != 0u;
}

// The vec4<u32> index within a slot's values where the stored row (y, z) of its apron begins.
fn row_start(y: u32, z: u32) -> u32 {
    return (ROW_WORDS / 4u) * (y + APRON * z);
}

// The vec4<u32> at index `w` of a slot's values, from the binding that holds the slot.
fn brick_word(slot: u32, w: u32) -> vec4<u32> {
    if BRICK_PARTS == 1u {
        return brick_values[slot * (BRICK_WORDS / 4u) + w];
    }
    let per = Q.slots_per_part;
    let i = (slot % per) * (BRICK_WORDS / 4u) + w;
    switch slot / per {
        case 0u: { return brick_values[i]; }
        case 1u: { return brick_values_1[i]; }
        case 2u: { return brick_values_2[i]; }
        default: { return brick_values_3[i]; }
    }
}

// Field value of voxel cell + o, o in -1 ..= 2 per axis, from the cell's brick.
fn brick_value(slot: u32, cell: vec3<u32>, o: vec3<i32>) -> f32 {
    let q = vec3<u32>(vec3<i32>(cell % BRICK) + o + vec3<i32>(1));
    let half = select(0u, 1u, q.x >= 8u);
    let i = q.x - 4u * half;
    let w = brick_word(slot, row_start(q.y, q.z) + half);
    let pair = unpack2x16float(select(select(w.x, w.y, i >= 2u), select(w.z, w.w, i >= 6u), i >= 4u));
    return select(pair.x, pair.y, (i & 1u) == 1u);
}

// One stencil row, values first ..= first + 3 of the eight half floats in w (first = 0..4).
fn stencil_row(w: vec4<u32>, first: u32) -> vec4<f32> {
    let a = unpack2x16float(w.x);
    let b = unpack2x16float(w.y);
    let c = unpack2x16float(w.z);
    let d = unpack2x16float(w.w);
    switch first {
        case 0u: { return vec4<f32>(a, b); }
        case 1u: { return vec4<f32>(a.y, b, c.x); }
        case 2u: { return vec4<f32>(b, c); }
        case 3u: { return vec4<f32>(b.y, c, d.x); }
        default: { return vec4<f32>(c, d); }
    }
}

// The 4×4×4 field values around a cell, one x row per vec4: s[j + 4k][i] is voxel
// cell + (i-1, j-1, k-1) (the CPU twin's flat s[i + 4j + 16k]). One load per row: the row half
// that holds the stencil's four values. Written out row by row: lavapipe runs dynamically
// indexed private arrays as per-lane loops, so every stencil index here is a constant.
fn cell_samples(slot: u32, cell: vec3<u32>) -> array<vec4<f32>, 16> {
    let l = cell % BRICK;
    let half = select(0u, 1u, l.x > 4u);
    let f = l.x - 4u * half;
    let base = row_start(l.y, l.z) + half;
    let ry = ROW_WORDS / 4u;
    let rz = (ROW_WORDS / 4u) * APRON;
    return array<vec4<f32>, 16>(
        stencil_row(brick_word(slot, base), f), stencil_row(brick_word(slot, base + ry), f),
        stencil_row(brick_word(slot, base + 2u * ry), f),
        stencil_row(brick_word(slot, base + 3u * ry), f),
        stencil_row(brick_word(slot, base + rz), f), stencil_row(brick_word(slot, base + rz + ry), f),
        stencil_row(brick_word(slot, base + rz + 2u * ry), f),
        stencil_row(brick_word(slot, base + rz + 3u * ry), f),
        stencil_row(brick_word(slot, base + 2u * rz), f),
        stencil_row(brick_word(slot, base + 2u * rz + ry), f),
        stencil_row(brick_word(slot, base + 2u * rz + 2u * ry), f),
        stencil_row(brick_word(slot, base + 2u * rz + 3u * ry), f),
        stencil_row(brick_word(slot, base + 3u * rz), f),
        stencil_row(brick_word(slot, base + 3u * rz + ry), f),
        stencil_row(brick_word(slot, base + 3u * rz + 2u * ry), f),
        stencil_row(brick_word(slot, base + 3u * rz + 3u * ry), f),
    );
}
