//! The last few problems and prepared scenarios, by their description: sampling a road costs more
//! than simulating one design, so a loop of single-design calls builds each scenario once.
//! A hit is a description equal in every field, so it builds exactly what a miss would.

use std::sync::Mutex;

/// Entries kept: a notebook alternates between a few scenarios at most.
const CAPACITY: usize = 8;

/// A small most-recently-used cache of values built from keys.
pub struct Recent<K, V> {
    entries: Mutex<Vec<(K, V)>>,
}

impl<K: PartialEq + Clone, V: Clone> Recent<K, V> {
    pub const fn new() -> Self {
        Self { entries: Mutex::new(Vec::new()) }
    }

    /// The value built from `key`: a copy of the kept one, else `build(key)`, kept.
    pub fn get_or_build<E>(&self, key: &K, build: impl FnOnce(&K) -> Result<V, E>) -> Result<V, E> {
        if let Some(value) = self.lock().iter().find(|(k, _)| k == key).map(|(_, v)| v.clone()) {
            return Ok(value);
        }
        // Built outside the lock: another thread may build the same value meanwhile, harmlessly.
        let value = build(key)?;
        let mut entries = self.lock();
        entries.retain(|(k, _)| k != key);
        entries.insert(0, (key.clone(), value.clone()));
        entries.truncate(CAPACITY);
        Ok(value)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<(K, V)>> {
        // A panic while holding the lock leaves a valid list (every change is one call).
        self.entries.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}
