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

/// Maps `f` over `items` on up to `threads` threads (0: one per core) and
/// returns the results in the order of `items`. Threads take the next item
/// as they finish one, so uneven costs balance. One thread or one item runs
/// inline, without spawning. A panic in `f` is resumed on the caller.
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
    let threads = thread_count(threads).min(items.len());
    if threads <= 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let mut indexed: Vec<(usize, R)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else {
                            return mine;
                        };
                        mine.push((i, f(item)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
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
