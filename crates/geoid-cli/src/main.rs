//! `geoid`: consistent intrinsic decompositions (albedo, roughness, metallicity) across an
//! unordered set of photos of one scene (Geo-ID). This binary links no tensor engine: it runs
//! the engine-free commands itself and hands the model commands to `geoid-torch` (see the
//! library's docs).

use std::process::ExitCode;

/// mimalloc keeps freed memory for reuse: phase 2 allocates and frees hundreds of megabytes in
/// large blocks, which the system allocator maps fresh each time (a page fault per 4 KiB).
/// With its transparent-huge-page advice (2 MiB pages: a fault and a TLB entry per 2 MiB; the
/// mimalloc 3 the crate builds purges freed memory only after a second): on the 2-core AMD VM,
/// phase 2 at 128 views takes 17.5 s instead of 21.8 (peak 2.60 GB instead of 2.42), at 16 views
/// 0.975 s instead of 1.010, the output byte for byte the same (docs/bench/consensus.md). An
/// earlier mimalloc on the Xeon VM lost a fifth of phase 2's CPU time to the advice.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    ExitCode::from(geoid_cli::engine_free::main(std::env::args_os().collect()))
}
