//! An order-preserving parallel map on scoped threads. Results come back in
//! input order whatever the scheduling, so a parallel run gives what a
//! serial one gives: the loop-closure search and the simulator's seeds use
//! it and stay deterministic.

use std::sync::atomic::{AtomicUsize, Ordering};

/// The number of threads `threads` asks for: itself, or one per core for 0.
pub fn thread_count(threads: usize) -> usize {
    if threads > 0 {
        threads
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Helper threads that calls of [`map_in_order`] with `threads = 0` hold
/// now, across the process.
static SHARED_HELPERS: AtomicUsize = AtomicUsize::new(0);

/// Helper threads taken from the process's share (one per core but the
/// caller's), given back on drop.
struct SharedHelpers(usize);

impl SharedHelpers {
    /// Up to `wanted` helpers, as many as are free.
    fn take(wanted: usize) -> Self {
        let limit = thread_count(0).saturating_sub(1);
        let mut held = SHARED_HELPERS.load(Ordering::Relaxed);
        loop {
            let n = wanted.min(limit.saturating_sub(held));
            if n == 0 {
                return Self(0);
            }
            match SHARED_HELPERS.compare_exchange_weak(
                held,
                held + n,
                Ordering::AcqRel,
                Ordering::Relaxed,
            ) {
                Ok(_) => return Self(n),
                Err(now) => held = now,
            }
        }
    }
}

impl Drop for SharedHelpers {
    fn drop(&mut self) {
        SHARED_HELPERS.fetch_sub(self.0, Ordering::AcqRel);
    }
}

/// Maps `f` over `items` and returns the results in the order of `items`.
/// The caller works on them with helper threads: `threads − 1` of them, or
/// for `threads = 0` as many of one per core but the caller's as no other
/// such call holds, so that sessions searching at once share the cores
/// instead of each taking them all. Threads take the next item as they
/// finish one, so uneven costs balance. Without helpers, or with one item,
/// it runs inline. A panic in `f` is resumed on the caller.
///
/// ```
/// use mapwright_engine::parallel::map_in_order;
/// let squares = map_in_order(&[1, 2, 3, 4, 5], 2, |x| x * x);
/// assert_eq!(squares, [1, 4, 9, 16, 25]);
/// ```
pub fn map_in_order<T, R, F>(items: &[T], threads: usize, f: F) -> Vec<R>
where
    T: Sync,
    R: Send,
    F: Fn(&T) -> R + Sync,
{
    let wanted = items.len().saturating_sub(1);
    // Held until the map is done, then given back.
    let shared = (threads == 0).then(|| SharedHelpers::take(wanted));
    let helpers = shared
        .as_ref()
        .map_or((threads.max(1) - 1).min(wanted), |s| s.0);
    if helpers == 0 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let work = || {
        let mut mine = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(i) else {
                return mine;
            };
            mine.push((i, f(item)));
        }
    };
    let mut indexed: Vec<(usize, R)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..helpers).map(|_| s.spawn(work)).collect();
        let mut all = work();
        for w in workers {
            all.extend(w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
        }
        all
    });
    indexed.sort_unstable_by_key(|(i, _)| *i);
    indexed.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_keep_the_input_order_for_any_thread_count() {
        let items: Vec<u64> = (0..200).collect();
        // Uneven costs, so threads finish out of order.
        let f = |&x: &u64| (0..(x % 7) * 1000).fold(x, |a, b| a.wrapping_mul(31) ^ b);
        let serial: Vec<u64> = items.iter().map(f).collect();
        for threads in [0, 1, 2, 3, 8, 500] {
            assert_eq!(
                map_in_order(&items, threads, f),
                serial,
                "{threads} threads"
            );
        }
        assert!(map_in_order(&[] as &[u64], 4, f).is_empty());
    }

    #[test]
    fn callers_at_once_share_one_helper_per_core() {
        let callers = 4;
        let cores = thread_count(0);
        let (active, most) = (AtomicUsize::new(0), AtomicUsize::new(0));
        let f = |&x: &u64| {
            let now = active.fetch_add(1, Ordering::SeqCst) + 1;
            most.fetch_max(now, Ordering::SeqCst);
            std::thread::sleep(std::time::Duration::from_millis(2));
            active.fetch_sub(1, Ordering::SeqCst);
            x + 1
        };
        let items: Vec<u64> = (0..40).collect();
        std::thread::scope(|s| {
            for _ in 0..callers {
                s.spawn(|| assert_eq!(map_in_order(&items, 0, f)[39], 40));
            }
        });
        // Each caller works, and the helpers come from one shared share.
        let bound = callers + cores - 1;
        assert!(most.load(Ordering::SeqCst) <= bound, "over {bound} at once");
    }

    #[test]
    fn a_panic_reaches_the_caller() {
        let caught = std::panic::catch_unwind(|| {
            map_in_order(&[1, 2, 3, 4], 2, |&x| {
                assert_ne!(x, 3, "boom");
                x
            })
        });
        assert!(caught.is_err());
    }
}
