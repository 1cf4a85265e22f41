//! The instances and FMU states this library handed out and has not freed.
//!
//! FMI 2.0 passes both as bare pointers; an importer that frees an instance twice, steps one it freed
//! or hands back a pointer that was never a state would make this library free or read memory it does
//! not own (a glibc abort, a segfault, a silent fmi2OK). Every entry point checks its pointers here
//! first and answers `fmi2Error` to one that is not live, without dereferencing it.
//!
//! The lock is held only for the lookup, never while an instance works: two instances step in
//! parallel threads as before (FMI 2.0 does not allow two threads on the same instance at once).

use std::collections::{HashMap, HashSet};
use std::sync::{Mutex, MutexGuard};

#[derive(Default)]
struct Live {
    instances: HashSet<usize>,
    /// State address → the instance that made it (freed with it).
    states: HashMap<usize, usize>,
}

static LIVE: Mutex<Option<Live>> = Mutex::new(None);

fn live() -> MutexGuard<'static, Option<Live>> {
    // A panic while the lock was held (caught at the C border) leaves sets that are still consistent:
    // every update below is a single insert or remove.
    LIVE.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn with_live<T>(body: impl FnOnce(&mut Live) -> T) -> T {
    body(live().get_or_insert_with(Live::default))
}

pub fn add_instance(instance: usize) {
    with_live(|l| l.instances.insert(instance));
}

pub fn is_instance(instance: usize) -> bool {
    with_live(|l| l.instances.contains(&instance))
}

/// Forgets `instance`; returns whether it was live and the states it still owned (the caller frees
/// them: the importer can no longer free them through the instance it made them with).
pub fn remove_instance(instance: usize) -> Option<Vec<usize>> {
    with_live(|l| {
        if !l.instances.remove(&instance) {
            return None;
        }
        let owned: Vec<usize> = l.states.iter().filter(|(_, owner)| **owner == instance).map(|(s, _)| *s).collect();
        owned.iter().for_each(|s| {
            l.states.remove(s);
        });
        Some(owned)
    })
}

pub fn add_state(state: usize, owner: usize) {
    with_live(|l| l.states.insert(state, owner));
}

/// Whether `state` is a live FMU state. Any live instance may use it: a state carries its own parameters
/// (`Instance::restore` rebuilds the plant where they differ), as a master copying states between
/// instances of the same FMU expects.
pub fn is_state(state: usize) -> bool {
    with_live(|l| l.states.contains_key(&state))
}

/// Forgets `state`; returns whether it was live (only then may the caller free it).
pub fn remove_state(state: usize) -> bool {
    with_live(|l| l.states.remove(&state).is_some())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_instance_is_live_once_and_takes_its_states_with_it() {
        // Addresses no allocation returns (odd), so that parallel tests' real instances never collide.
        let (a, b) = (0x1001, 0x2001);
        add_instance(a);
        add_instance(b);
        add_state(0x1003, a);
        add_state(0x2003, b);
        assert!(is_instance(a) && is_state(0x1003));
        assert_eq!(remove_instance(a), Some(vec![0x1003]));
        assert_eq!(remove_instance(a), None, "a second free finds nothing");
        assert!(!is_state(0x1003) && is_state(0x2003));
        assert!(remove_state(0x2003) && !remove_state(0x2003));
        assert_eq!(remove_instance(b), Some(vec![]));
    }
}
