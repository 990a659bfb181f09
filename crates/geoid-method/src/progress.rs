//! How a stage tells its caller how far it got, without printing: the CLI shows bars on a
//! terminal, Python and Ray callers pass [`Silent`].

/// One task at a time: started, moved on, finished.
pub trait Progress {
    /// A task starts: `total` items, or `None` for one step of unknown length.
    fn start(&mut self, label: &str, total: Option<usize>);
    /// The running task is now doing `text`.
    fn message(&mut self, text: &str);
    /// One of the running task's items is done; `text` names the task's state.
    fn step(&mut self, text: &str);
    /// The running task is over.
    fn finish(&mut self);
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&mut self, _: &str, _: Option<usize>) {}
    fn message(&mut self, _: &str) {}
    fn step(&mut self, _: &str) {}
    fn finish(&mut self) {}
}
