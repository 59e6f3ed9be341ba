//! A run's cancel switch: set from any thread (a renderer's UI, a notebook's interrupt), a run
//! that holds it stops at its next sweep (on the GPU, before its next submission; in bricks,
//! before its next brick) with [`Error::Cancelled`], writing nothing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{Error, Result};

/// A shared cancel switch: clones are the same switch.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A switch not yet set.
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// Asks every run holding this switch to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// [`Error::Cancelled`] once the switch is set.
    pub fn check(&self) -> Result<()> {
        match self.is_cancelled() {
            true => Err(Error::Cancelled),
            false => Ok(()),
        }
    }
}

/// Checks an optional switch: none never cancels.
pub fn check(cancel: Option<&Cancel>) -> Result<()> {
    cancel.map_or(Ok(()), Cancel::check)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clone_is_the_same_switch() {
        let cancel = Cancel::new();
        let held = cancel.clone();
        assert!(held.check().is_ok() && check(None).is_ok());
        cancel.cancel();
        assert!(held.is_cancelled());
        assert!(matches!(check(Some(&held)), Err(Error::Cancelled)));
    }
}
