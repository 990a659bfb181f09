//! `geoid`: consistent intrinsic decompositions (albedo, roughness, metallicity) across an
//! unordered set of photos of one scene (Geo-ID). This binary links no tensor engine: it runs
//! the engine-free commands itself and hands the model commands to `geoid-torch` (see the
//! library's docs).

use std::process::ExitCode;

/// mimalloc, with its transparent-huge-page advice and without purging: see
/// [`geoid_cli::allocator`].
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    geoid_cli::allocator::keep_freed_memory();
    ExitCode::from(geoid_cli::engine_free::main(std::env::args_os().collect()))
}
