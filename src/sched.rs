//! How the service's threads ask the kernel for the cores: the training threads at a lower
//! priority (nice), the threads that answer requests with short time slices. No thesis
//! equations; README, "Running for weeks", has the measurements.

/// Sets the calling thread's nice value to `nice` (at most 19) if it is positive, with the
/// kernel's default time slice (a thread of a runtime whose threads ask for short slices
/// gives that up when it turns to long computations); a failure or another system leaves it
/// as it was.
pub fn nice_this_thread(nice: i32) {
    #[cfg(target_os = "linux")]
    if nice > 0 && !set_this_thread(nice.min(19), 0) {
        // SAFETY: no memory-safety preconditions; on Linux, PRIO_PROCESS with who 0 names the
        // calling thread, not the process.
        unsafe {
            libc::setpriority(libc::PRIO_PROCESS, 0, nice.min(19));
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

/// The time slice a request thread asks for, in nanoseconds (the kernel's least).
const SHORT_SLICE_NS: u64 = 100_000;

/// Asks for short time slices for the calling thread, keeping its nice value. Under EEVDF
/// (Linux 6.12 on) a thread whose slice is shorter than the running one's preempts it when it
/// wakes, where with equal slices a CPU-bound thread, even a niced one, may finish its slice
/// of about 3 ms first: that wait is the tail of a request's latency on a machine whose cores
/// the training keeps busy. Returns whether the kernel took it (older kernels ignore the
/// slice or refuse; both leave the thread as it was).
pub fn short_slices_this_thread() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: getpriority has no preconditions; errno is cleared first because -1 is
        // also a valid nice value.
        let nice = unsafe {
            *libc::__errno_location() = 0;
            libc::getpriority(libc::PRIO_PROCESS, 0)
        };
        set_this_thread(nice, SHORT_SLICE_NS)
    }
    #[cfg(not(target_os = "linux"))]
    false
}

/// `struct sched_attr` of `sched_setattr(2)`, its first version (56 bytes).
#[cfg(target_os = "linux")]
#[repr(C)]
struct SchedAttr {
    size: u32,
    policy: u32,
    flags: u64,
    nice: i32,
    priority: u32,
    /// For SCHED_OTHER, the requested slice (0: the kernel's default).
    runtime: u64,
    deadline: u64,
    period: u64,
    util_min: u32,
    util_max: u32,
}

/// The calling thread in SCHED_OTHER at `nice` with slices of `slice_ns` (0: the default).
#[cfg(target_os = "linux")]
fn set_this_thread(nice: i32, slice_ns: u64) -> bool {
    let attr = SchedAttr {
        size: std::mem::size_of::<SchedAttr>() as u32,
        policy: libc::SCHED_OTHER as u32,
        flags: 0,
        nice,
        priority: 0,
        runtime: slice_ns,
        deadline: 0,
        period: 0,
        util_min: 0,
        util_max: 0,
    };
    // SAFETY: `attr` is a valid sched_attr of the size it declares; pid 0 names the calling
    // thread.
    unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &attr as *const SchedAttr, 0) == 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    fn a_short_slice_keeps_the_thread_s_nice_value() {
        let nice = std::thread::spawn(|| {
            nice_this_thread(5);
            short_slices_this_thread();
            // SAFETY: a plain query of the calling thread's nice value.
            unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
        })
        .join()
        .unwrap();
        assert_eq!(nice, 5, "the slice request kept the nice value");
    }
}
