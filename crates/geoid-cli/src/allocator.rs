//! The allocator settings both binaries start with.
//!
//! Both binaries run on mimalloc (their `#[global_allocator]`): phase 2 allocates and frees
//! hundreds of megabytes in large blocks, which the system allocator maps fresh each time (a
//! page fault per 4 KiB), and mimalloc's transparent-huge-page advice makes each fault one of
//! 2 MiB. mimalloc 3 still hands freed memory back to the kernel a second after it is freed
//! ("purging"), and the next large block faults the same pages in again, each zeroed by the
//! kernel: at 128 views that was 20 K page faults and 5-9 s of system time per run. The commands
//! are short-lived processes that free and reuse the same few buffer sizes, so the binaries
//! keep freed memory until they exit instead (docs/bench/consensus.md, "Keeping freed memory").

/// `mi_option_purge_delay`'s place in mimalloc's `mi_option_e` (`libmimalloc-sys` names only
/// some of the options); `purge_delay_is_the_option_this_names` checks it against the default.
const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Tells mimalloc never to purge freed memory, unless `MIMALLOC_PURGE_DELAY` says otherwise
/// (mimalloc's own setting wins, so the old behaviour stays one variable away). Call it first
/// in `main`; the Python package, a long-lived process on the system allocator, does not.
pub fn keep_freed_memory() {
    // SAFETY: sets one integer of mimalloc's option table, which it reads at each purge.
    unsafe { libmimalloc_sys::mi_option_set_default(PURGE_DELAY, -1) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn purge_delay_is_the_option_this_names() {
        // mimalloc 3's default purge delay is 1000 ms, and no neighbouring option defaults to
        // it (eager commit delay, 14, is 1; NUMA nodes, 16, is 0); an environment setting
        // would override it.
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_some() {
            return;
        }
        // SAFETY: reads options.
        let [before, at, after] = [PURGE_DELAY - 1, PURGE_DELAY, PURGE_DELAY + 1]
            .map(|o| unsafe { libmimalloc_sys::mi_option_get(o) });
        assert_eq!((before, at, after), (1, 1000, 0));
    }
}
