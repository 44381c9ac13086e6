//! Independent work items on a few scoped threads, each thread pulling the next item when it is
//! done with one: the items differ in cost (a region's quantizer fit takes from 1 to 100 ms), so
//! a fixed share per thread would leave one idle. Results come back in item order, so a caller
//! that combines them in order gets the sequential result.
//!
//! Scoped threads rather than a global pool: they inherit the priority of the thread that spawns
//! them (the service's training thread runs at a lower one), and they borrow the caller's data.
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// `f` over `items` on up to `threads` threads (0: one per item), results in item order. One
/// thread, or one item, runs on the caller's thread.
pub fn map_pulled<T: Send, R: Send>(
    items: Vec<T>,
    threads: usize,
    f: impl Fn(T) -> R + Sync,
) -> Vec<R> {
    let n = items.len();
    let threads = if threads == 0 { n } else { threads.min(n) };
    if threads <= 1 {
        return items.into_iter().map(f).collect();
    }
    let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|t| Mutex::new(Some(t))).collect();
    let next = AtomicUsize::new(0);
    let pull = || {
        let mut out = Vec::new();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(slot) = slots.get(k) else { break };
            let item = slot
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .take()
                .expect("each item is pulled once");
            out.push((k, f(item)));
        }
        out
    };
    let mut results: Vec<(usize, R)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(pull)).collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    results.sort_unstable_by_key(|(k, _)| *k);
    results.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_item_order_whatever_the_threads() {
        let items: Vec<u64> = (0..37).collect();
        // Uneven costs, so that the threads finish out of order.
        let f = |x: u64| {
            std::thread::sleep(std::time::Duration::from_micros((x * 7919) % 500));
            x * x
        };
        let want: Vec<u64> = items.iter().map(|&x| x * x).collect();
        for threads in [0, 1, 2, 5, 100] {
            assert_eq!(
                map_pulled(items.clone(), threads, f),
                want,
                "{threads} threads"
            );
        }
        assert!(map_pulled(Vec::<u64>::new(), 2, f).is_empty());
    }

    #[test]
    fn a_panicking_item_panics_the_caller() {
        let r = std::panic::catch_unwind(|| {
            map_pulled(vec![1, 2, 3, 4], 2, |x| {
                assert_ne!(x, 3, "item 3");
                x
            })
        });
        assert!(r.is_err());
    }
}
