// Fused patch × exemplar scoring for real GPUs: workgroup tiles in shared memory.
//
// A workgroup of 128 invocations owns 64 patch rows of one task. Per class it sweeps the
// class's exemplar columns in tiles of 32, and the shared dimension in steps of 16 floats
// staged through workgroup memory; each invocation accumulates a 4×4 register block
// (rows tr + 16·i, columns tc + 8·j, with tr = index / 8, tc = index % 8). Column indices
// past the end of a class are clamped to its last column (a duplicate cannot change a
// max), rows past the end of a task to its last row (never written).
//
// At the end of a class each invocation's per-row max goes through workgroup memory to
// invocation `row`, which owns that row's decision: `step` and `store_decision` of
// score_common.wgsl, which is prepended to this file (structs, bindings, Eq. 5–7).

const BM: u32 = 64u;  // rows per workgroup
const BN: u32 = 32u;  // exemplar columns per tile
const BK4: u32 = 4u;  // vec4s of the shared dimension per stage (16 floats)
const TC: u32 = 8u;   // column groups

var<workgroup> xs: array<vec4<f32>, 256>; // [BM][BK4]
var<workgroup> qs: array<vec4<f32>, 128>; // [BN][BK4]
var<workgroup> red: array<f32, 512>;      // [BM][TC]

@compute @workgroup_size(128)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let task = tasks[params.task_base + wg.y];
    let first = wg.x * BM;
    // Workgroup-uniform: every invocation leaves together, so no barrier is skipped.
    if (first >= task.rows) {
        return;
    }
    let last = task.rows - 1u;
    let d4 = params.dim4;
    let eps = params.epsilon;
    let tr = li / TC;
    let tc = li % TC;

    // The decision of row `li` (invocations 0..BM own one row each).
    var d = Decision(0.0, 0.0, 0u, 0u);
    let own_row = task.row_start + min(first + li % BM, last);
    let own_inv = inv_norms[own_row];

    for (var c = 0u; c < task.n_classes; c += 1u) {
        let rg = ranges[task.class_base + c];
        let top = max(rg.hi, 1u) - 1u;
        var m = vec4<f32>(NEG_MAX);
        for (var j0 = rg.lo; j0 < rg.hi; j0 += BN) {
            var a0 = vec4<f32>(0.0);
            var a1 = vec4<f32>(0.0);
            var a2 = vec4<f32>(0.0);
            var a3 = vec4<f32>(0.0);
            for (var k0 = 0u; k0 < d4; k0 += BK4) {
                workgroupBarrier();
                // Stage 64 rows × 4 vec4 (2 per invocation) and 32 columns × 4 vec4 (1 each).
                for (var e = li; e < BM * BK4; e += 128u) {
                    let r = e / BK4;
                    let k = k0 + e % BK4;
                    let row = task.row_start + min(first + r, last);
                    xs[e] = select(vec4<f32>(0.0), patches[row * d4 + k], k < d4);
                }
                {
                    let col = min(j0 + li / BK4, top);
                    let k = k0 + li % BK4;
                    qs[li] = select(vec4<f32>(0.0), exemplars[col * d4 + k], k < d4);
                }
                workgroupBarrier();
                for (var k = 0u; k < BK4; k += 1u) {
                    let q = mat4x4<f32>(qs[tc * BK4 + k], qs[(tc + 8u) * BK4 + k],
                                        qs[(tc + 16u) * BK4 + k], qs[(tc + 24u) * BK4 + k]);
                    a0 += xs[tr * BK4 + k] * q;
                    a1 += xs[(tr + 16u) * BK4 + k] * q;
                    a2 += xs[(tr + 32u) * BK4 + k] * q;
                    a3 += xs[(tr + 48u) * BK4 + k] * q;
                }
            }
            m = max(m, vec4<f32>(hmax(a0), hmax(a1), hmax(a2), hmax(a3)));
        }
        // Row max across the 8 column groups, through workgroup memory.
        workgroupBarrier();
        red[tr * TC + tc] = m.x;
        red[(tr + 16u) * TC + tc] = m.y;
        red[(tr + 32u) * TC + tc] = m.z;
        red[(tr + 48u) * TC + tc] = m.w;
        workgroupBarrier();
        if (li < BM) {
            var mx = NEG_MAX;
            for (var t = 0u; t < TC; t += 1u) {
                mx = max(mx, red[li * TC + t]);
            }
            let s = select(mx * own_inv, 0.0, rg.lo >= rg.hi);
            step(&d, s, rg.sigma, c + 1u, eps);
        }
    }
    if (li < BM && first + li < task.rows) {
        store_decision(d, task.out_start + first + li, eps);
    }
}
