//! The cores this process may run on, read once per process (a leaf: the runtime's other rooms ask it).

/// The cores this process may run on (sorted ids), read once per process, before any thread is pinned:
/// `core_affinity::get_core_ids` answers for the calling thread, so reading it again from a pinned thread
/// would see one core.
pub fn allowed_cores() -> Vec<usize> {
    static ALLOWED: std::sync::OnceLock<Vec<usize>> = std::sync::OnceLock::new();
    ALLOWED
        .get_or_init(|| {
            let mut ids: Vec<usize> = core_affinity::get_core_ids()
                .unwrap_or_default()
                .into_iter()
                .map(|c| c.id)
                .collect();
            ids.sort_unstable();
            if ids.is_empty() {
                ids.push(0);
            }
            ids
        })
        .clone()
}
