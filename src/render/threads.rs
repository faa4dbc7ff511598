//! Joining the threads that render.
//!
//! `std::thread::scope` returns once every scoped closure has returned, not once the threads
//! have exited: a thread the scope joins implicitly may still be running its thread-local
//! destructors when the scope's caller goes on. A thread that made EGL calls owns per-thread
//! state in libglvnd (`libEGL.so.1` and `libGLdispatch.so.0` free it in `pthread_key`
//! destructors), and libglvnd's own destructor at `exit` frees every such state that is still
//! listed. A worker that was still between its closure's end and its key destructors when
//! `main` returned therefore freed the same block as `exit` did: `double free or corruption
//! (fasttop)` or `corrupted size vs. prev_size in fastbins` after everything was printed
//! (issue 14, docs/hardening.md). Every scope whose threads may render joins them with
//! [`join_all`], which waits for each thread's exit (`pthread_join`).

use std::thread::ScopedJoinHandle;

/// Joins every handle, waiting for each thread to exit (its thread-local destructors
/// included), and returns the results in order; then re-raises the first panic, as the
/// scope would have.
pub fn join_all<'scope, T>(
    handles: impl IntoIterator<Item = ScopedJoinHandle<'scope, T>>,
) -> Vec<T> {
    let mut out = Vec::new();
    let mut panic = None;
    for handle in handles {
        match handle.join() {
            Ok(v) => out.push(v),
            Err(p) => {
                panic.get_or_insert(p);
            }
        }
    }
    if let Some(p) = panic {
        std::panic::resume_unwind(p);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    static DESTRUCTED: AtomicBool = AtomicBool::new(false);

    struct SlowDrop;

    impl Drop for SlowDrop {
        fn drop(&mut self) {
            std::thread::sleep(Duration::from_millis(100));
            DESTRUCTED.store(true, Ordering::SeqCst);
        }
    }

    thread_local! {
        static SLOW: SlowDrop = const { SlowDrop };
    }

    /// A thread's thread-local destructor (standing in for libglvnd's per-thread EGL state)
    /// has finished by the time `join_all` returns.
    #[test]
    fn join_all_waits_for_thread_local_destructors() {
        let got = std::thread::scope(|s| {
            let handles = vec![s.spawn(|| {
                SLOW.with(|_| ());
                7
            })];
            join_all(handles)
        });
        assert_eq!(got, vec![7]);
        assert!(DESTRUCTED.load(Ordering::SeqCst));
    }

    #[test]
    fn join_all_re_raises_a_workers_panic_after_joining_all() {
        let joined = std::sync::atomic::AtomicUsize::new(0);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            std::thread::scope(|s| {
                let handles = vec![
                    s.spawn(|| panic!("worker failed")),
                    s.spawn(|| {
                        std::thread::sleep(Duration::from_millis(50));
                        joined.fetch_add(1, Ordering::SeqCst);
                    }),
                ];
                join_all(handles)
            })
        }));
        assert!(r.is_err());
        assert_eq!(joined.load(Ordering::SeqCst), 1);
    }
}
