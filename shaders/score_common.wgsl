// Shared by the three score kernels and prepended to each of them (see src/score/shaders.rs):
// the uniform and storage layout the host binds (mirrored by the #[repr(C)] structs in
// src/score/gpu.rs), and the per-patch decision of Eq. 5–7.
//
// Decision: score_c = max_j(x·q̂_j) · (1/‖x‖), threshold, argmax with ties to the lower
// class, and a `near` flag where any score lies within epsilon of its threshold or the top
// two thresholded scores lie within epsilon; the host re-decides those in f64. Output code
// = class | near << 8.

struct Params {
    task_base: u32,
    dim4: u32,
    epsilon: f32,
    _pad: u32,
}

struct Task {
    row_start: u32,  // first row inside the bound patch slab
    rows: u32,       // rows of this task
    out_start: u32,  // index of the first row's result
    class_base: u32, // first entry of `ranges` for this job
    n_classes: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

struct ClassRange {
    lo: u32,    // first exemplar row (into `exemplars`, in rows of dim4 vec4s)
    hi: u32,    // one past the last; lo == hi is an empty class (score 0)
    sigma: f32, // the class threshold
    _pad: u32,
}

struct Decision {
    best: f32,
    runner: f32,
    cls: u32,
    near: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> patches: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> inv_norms: array<f32>;
@group(0) @binding(3) var<storage, read> exemplars: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> tasks: array<Task>;
@group(0) @binding(5) var<storage, read> ranges: array<ClassRange>;
@group(0) @binding(6) var<storage, read_write> scores: array<f32>;
@group(0) @binding(7) var<storage, read_write> codes: array<u32>;

const NEG_MAX: f32 = -3.4028235e38;

fn hmax(v: vec4<f32>) -> f32 {
    return max(max(v.x, v.y), max(v.z, v.w));
}

// One class step of the sequential argmax (the same rule as `decide` on the host).
fn step(d: ptr<function, Decision>, s: f32, sigma: f32, cls: u32, eps: f32) {
    if (abs(s - sigma) <= eps) {
        (*d).near = 1u;
    }
    let t = select(0.0, s, s >= sigma);
    if (t > (*d).best) {
        (*d).runner = (*d).best;
        (*d).best = t;
        (*d).cls = cls;
    } else if (t > (*d).runner) {
        (*d).runner = t;
    }
}

// Writes a finished decision to result `out`, flagging a near tie of the top two.
fn store_decision(d: Decision, out: u32, eps: f32) {
    var near = d.near;
    if (d.runner > 0.0 && d.best - d.runner <= eps) {
        near = 1u;
    }
    scores[out] = d.best;
    codes[out] = d.cls | (near << 8u);
}
