//! The structs the kernels read, laid out exactly as the WGSL declares them (`#[repr(C)]`,
//! bytemuck `Pod`, with size asserts).

/// Per-dispatch parameters of the fused kernel (`Params` in the WGSL).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct ScoreUniform {
    pub(super) task_base: u32,
    pub(super) dim4: u32,
    pub(super) epsilon: f32,
    pub(super) _pad: u32,
}

/// A run of patch rows of one job inside one slab (`Task` in the WGSL).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct Task {
    pub(super) row_start: u32,
    pub(super) rows: u32,
    pub(super) out_start: u32,
    pub(super) class_base: u32,
    pub(super) n_classes: u32,
    pub(super) _pad: [u32; 3],
}

/// One class's exemplar rows and threshold (`ClassRange` in the WGSL).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct ClassRange {
    pub(super) lo: u32,
    pub(super) hi: u32,
    pub(super) sigma: f32,
    pub(super) _pad: u32,
}

/// Parameters of the counts kernel (`CountParams` in the WGSL).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct CountUniform {
    pub(super) patches: u32,
    pub(super) classes: u32,
    pub(super) blocks: u32,
    pub(super) _pad: u32,
}

const _: () = assert!(std::mem::size_of::<ScoreUniform>() == 16);
const _: () = assert!(std::mem::size_of::<Task>() == 32);
const _: () = assert!(std::mem::size_of::<ClassRange>() == 16);
const _: () = assert!(std::mem::size_of::<CountUniform>() == 16);
