// Fused patch × exemplar scoring for CPU adapters (lavapipe): register tiles, no
// workgroup memory, no barriers.
//
// Each invocation owns 8 consecutive patch rows of one task and walks every class of the
// task's job; per class it takes exemplar columns 4 at a time, so one step of the k loop
// is 8 row loads, 4 column loads and 8 vec4×mat4 products (128 FMAs). Column indices past
// the end of a class are clamped to its last column: a duplicate cannot change a max.
// Rows past the end of a task are clamped the same way and never written.
//
// Epilogue per patch: the decision of score_common.wgsl (prepended), per class in order.

const ROWS: u32 = 8u;
const WG: u32 = 16u;

fn finish(d: Decision, row: u32, task: Task, eps: f32) {
    if (row < task.rows) {
        store_decision(d, task.out_start + row, eps);
    }
}

@compute @workgroup_size(16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let task = tasks[params.task_base + wg.y];
    let first = (wg.x * WG + li) * ROWS;
    if (first >= task.rows) {
        return;
    }
    let last = task.rows - 1u;
    let d4 = params.dim4;
    let eps = params.epsilon;
    let r0 = task.row_start + first;
    let rl = task.row_start + last;
    let b0 = r0 * d4;
    let b1 = min(r0 + 1u, rl) * d4;
    let b2 = min(r0 + 2u, rl) * d4;
    let b3 = min(r0 + 3u, rl) * d4;
    let b4 = min(r0 + 4u, rl) * d4;
    let b5 = min(r0 + 5u, rl) * d4;
    let b6 = min(r0 + 6u, rl) * d4;
    let b7 = min(r0 + 7u, rl) * d4;
    let i0 = inv_norms[r0];
    let i1 = inv_norms[min(r0 + 1u, rl)];
    let i2 = inv_norms[min(r0 + 2u, rl)];
    let i3 = inv_norms[min(r0 + 3u, rl)];
    let i4 = inv_norms[min(r0 + 4u, rl)];
    let i5 = inv_norms[min(r0 + 5u, rl)];
    let i6 = inv_norms[min(r0 + 6u, rl)];
    let i7 = inv_norms[min(r0 + 7u, rl)];

    let zero = Decision(0.0, 0.0, 0u, 0u);
    var d0 = zero; var d1 = zero; var d2 = zero; var d3 = zero;
    var d4s = zero; var d5 = zero; var d6 = zero; var d7 = zero;

    for (var c = 0u; c < task.n_classes; c += 1u) {
        let rg = ranges[task.class_base + c];
        var m0 = NEG_MAX; var m1 = NEG_MAX; var m2 = NEG_MAX; var m3 = NEG_MAX;
        var m4 = NEG_MAX; var m5 = NEG_MAX; var m6 = NEG_MAX; var m7 = NEG_MAX;
        let top = max(rg.hi, 1u) - 1u;
        for (var j = rg.lo; j < rg.hi; j += 4u) {
            let q0 = j * d4;
            let q1 = min(j + 1u, top) * d4;
            let q2 = min(j + 2u, top) * d4;
            let q3 = min(j + 3u, top) * d4;
            var a0 = vec4<f32>(0.0); var a1 = vec4<f32>(0.0);
            var a2 = vec4<f32>(0.0); var a3 = vec4<f32>(0.0);
            var a4 = vec4<f32>(0.0); var a5 = vec4<f32>(0.0);
            var a6 = vec4<f32>(0.0); var a7 = vec4<f32>(0.0);
            for (var k = 0u; k < d4; k += 1u) {
                let q = mat4x4<f32>(exemplars[q0 + k], exemplars[q1 + k],
                                    exemplars[q2 + k], exemplars[q3 + k]);
                a0 += patches[b0 + k] * q;
                a1 += patches[b1 + k] * q;
                a2 += patches[b2 + k] * q;
                a3 += patches[b3 + k] * q;
                a4 += patches[b4 + k] * q;
                a5 += patches[b5 + k] * q;
                a6 += patches[b6 + k] * q;
                a7 += patches[b7 + k] * q;
            }
            m0 = max(m0, hmax(a0)); m1 = max(m1, hmax(a1));
            m2 = max(m2, hmax(a2)); m3 = max(m3, hmax(a3));
            m4 = max(m4, hmax(a4)); m5 = max(m5, hmax(a5));
            m6 = max(m6, hmax(a6)); m7 = max(m7, hmax(a7));
        }
        let empty = rg.lo >= rg.hi;
        let cls = c + 1u;
        step(&d0, select(m0 * i0, 0.0, empty), rg.sigma, cls, eps);
        step(&d1, select(m1 * i1, 0.0, empty), rg.sigma, cls, eps);
        step(&d2, select(m2 * i2, 0.0, empty), rg.sigma, cls, eps);
        step(&d3, select(m3 * i3, 0.0, empty), rg.sigma, cls, eps);
        step(&d4s, select(m4 * i4, 0.0, empty), rg.sigma, cls, eps);
        step(&d5, select(m5 * i5, 0.0, empty), rg.sigma, cls, eps);
        step(&d6, select(m6 * i6, 0.0, empty), rg.sigma, cls, eps);
        step(&d7, select(m7 * i7, 0.0, empty), rg.sigma, cls, eps);
    }
    finish(d0, first, task, eps);
    finish(d1, first + 1u, task, eps);
    finish(d2, first + 2u, task, eps);
    finish(d3, first + 3u, task, eps);
    finish(d4s, first + 4u, task, eps);
    finish(d5, first + 5u, task, eps);
    finish(d6, first + 6u, task, eps);
    finish(d7, first + 7u, task, eps);
}
