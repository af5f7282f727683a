// Fused patch × exemplar scoring for real GPUs that offer subgroups: the same workgroup
// tiles as score_tiled.wgsl, but the per-row max across the 8 column groups is a
// butterfly of subgroup shuffles instead of a trip through workgroup memory and two
// barriers per class.
//
// The (row group, column group) of an invocation comes from its subgroup ids, so the 8
// column groups of a row group are 8 adjacent lanes of one subgroup whatever the mapping
// from local index to lane. The host picks this kernel only where every subgroup size
// lies in 8..=128 and divides the workgroup of 128. After the butterfly, lane tc < 4 of
// a row group owns row tr + 16·tc and its decision (`step` and `store_decision` of
// score_common.wgsl, which is prepended to this file). (naga 30 takes subgroup builtins
// without an `enable` directive, gated by the device's SUBGROUP feature, and refuses
// `enable subgroups;`.)

const BM: u32 = 64u;  // rows per workgroup
const BN: u32 = 32u;  // exemplar columns per tile
const BK4: u32 = 4u;  // vec4s of the shared dimension per stage (16 floats)
const TC: u32 = 8u;   // column groups

var<workgroup> xs: array<vec4<f32>, 256>; // [BM][BK4]
var<workgroup> qs: array<vec4<f32>, 128>; // [BN][BK4]

@compute @workgroup_size(128)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(subgroup_id) sg: u32,
    @builtin(subgroup_size) sg_size: u32,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let task = tasks[params.task_base + wg.y];
    let first = wg.x * BM;
    // Workgroup-uniform: every invocation leaves together, so no barrier is skipped.
    if (first >= task.rows) {
        return;
    }
    let last = task.rows - 1u;
    let d4 = params.dim4;
    let eps = params.epsilon;
    let tc = lane % TC;
    let tr = sg * (sg_size / TC) + lane / TC;
    let own = tr + 16u * tc; // the row whose decision this lane owns, where tc < 4

    var d = Decision(0.0, 0.0, 0u, 0u);
    let own_row = task.row_start + min(first + own % BM, last);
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
        // Row max across the 8 column groups: lanes tc and tc ^ 1, ^ 2, ^ 4.
        m = max(m, subgroupShuffleXor(m, 1u));
        m = max(m, subgroupShuffleXor(m, 2u));
        m = max(m, subgroupShuffleXor(m, 4u));
        if (tc < 4u) {
            let mx = m[tc];
            let s = select(mx * own_inv, 0.0, rg.lo >= rg.hi);
            step(&d, s, rg.sigma, c + 1u, eps);
        }
    }
    if (tc < 4u && first + own < task.rows) {
        store_decision(d, task.out_start + first + own, eps);
    }
}
