//! Nothing to call: this crate's build script checks, next to torch-sys's (cargo runs the two
//! side by side, and this one is done first in practice), that the libtorch tch needs can be
//! found, and otherwise stops the build with the command that installs it (torch-sys's own
//! message does not know this project's set-up).
#![deny(missing_docs)]
