//! The one integration-test binary: a module per area, shared helpers in `common`.

mod common;
mod gpu;
