// Class counts per image (Eq. 8) and per sub-block, from the fused kernel's codes.
//
// One workgroup per job; its invocations stride over the job's patches and add into the
// job's counters with atomics. Layout per job: `classes` image counts, then
// `blocks × classes` sub-block counts (block-major). The host clears the counters first,
// and afterwards moves any patch it re-decides in f64 from its old class to its new one.

struct CountParams {
    patches: u32, // patches per image (rows per job)
    classes: u32,
    blocks: u32, // split × split
    _pad: u32,
}

@group(0) @binding(0) var<uniform> cp: CountParams;
@group(0) @binding(1) var<storage, read> codes: array<u32>;
@group(0) @binding(2) var<storage, read> block_of: array<u32>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;

const WG: u32 = 64u;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let job = wg.x;
    let base = job * cp.classes * (1u + cp.blocks);
    for (var p = li; p < cp.patches; p += WG) {
        let cls = codes[job * cp.patches + p] & 0xffu;
        if (cls > 0u) {
            atomicAdd(&counts[base + cls - 1u], 1u);
            atomicAdd(&counts[base + cp.classes + block_of[p] * cp.classes + cls - 1u], 1u);
        }
    }
}
