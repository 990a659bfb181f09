//! `geoid`: consistent intrinsic decompositions (albedo, roughness, metallicity) across an
//! unordered set of photos of one scene (Geo-ID). This binary links no tensor engine: it runs
//! the engine-free commands itself and hands the model commands to `geoid-torch` (see the
//! library's docs).

use std::process::ExitCode;

/// mimalloc keeps freed memory for reuse: phase 2 allocates and frees hundreds of megabytes in
/// large blocks, which the system allocator maps fresh each time (a page fault per 4 KiB).
/// Built without its transparent-huge-page advice (`no_thp`): on the 2-core VM every fault on
/// an advised region zeroed a whole 2 MiB page, and regions purged and reused were zeroed again,
/// which cost a fifth of phase 2's CPU time.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    ExitCode::from(geoid_cli::engine_free::main(std::env::args_os().collect()))
}
