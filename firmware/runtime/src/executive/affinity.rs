//! CPU affinity (Linux `sched_{get,set}affinity(2)`, `pthread_setaffinity_np(3)`,
//! `sched_getcpu(3)`), for keeping a lockstep simulator and its firmware on two different CPUs.
//!
//! Why: both sides of a lockstep link spin briefly before they block (cbfly-link's
//! `transport::spin`), which pays only while each runs on its own CPU. A blocking wake-up may
//! place the woken side on the waker's CPU; from then on each spin keeps the other side off
//! that CPU, the spins give up and every hand-over goes through the scheduler, and nothing
//! separates the two again (they are never runnable at the same time, so the load balancer
//! has nothing to move). Pinning them apart once, before the run, rules that state out.
//! Elsewhere than on Linux every call reports `Unsupported`.

use std::io;
use std::os::unix::thread::RawPthread;

/// The CPUs `tid` (0: the calling thread) may run on, in increasing order.
pub fn allowed(tid: u32) -> io::Result<Vec<usize>> {
    imp::allowed(tid)
}

/// Lets `tid` (0: the calling thread; a process id names its main thread) run on `cpus` only.
pub fn set(tid: u32, cpus: &[usize]) -> io::Result<()> {
    imp::set(tid, cpus)
}

/// Lets the thread `thread` (e.g. `JoinHandleExt::as_pthread_t`) run on `cpus` only.
pub fn set_thread(thread: RawPthread, cpus: &[usize]) -> io::Result<()> {
    imp::set_thread(thread, cpus)
}

/// The CPU the calling thread runs on at this moment.
pub fn current() -> Option<usize> {
    imp::current()
}

/// Two different CPUs of `allowed` for a lockstep pair, `(this side's, the peer's)`: the one
/// this thread runs on (`now`, when allowed; else the first) and the next allowed one after
/// it, wrapping around. `None` with fewer than two.
pub fn pick_pair(allowed: &[usize], now: Option<usize>) -> Option<(usize, usize)> {
    if allowed.len() < 2 {
        return None;
    }
    let i = now
        .and_then(|c| allowed.iter().position(|&a| a == c))
        .unwrap_or(0);
    Some((allowed[i], allowed[(i + 1) % allowed.len()]))
}

/// [`pick_pair`] for the calling thread's CPUs.
pub fn pair() -> Option<(usize, usize)> {
    pick_pair(&allowed(0).ok()?, current())
}

#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
mod imp {
    use std::io;
    use std::os::unix::thread::RawPthread;

    fn cpu_set(cpus: &[usize]) -> io::Result<libc::cpu_set_t> {
        // SAFETY: cpu_set_t is plain data (a bit array); all zeroes is the empty set.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        for &c in cpus {
            if c >= libc::CPU_SETSIZE as usize {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("CPU {c} is beyond CPU_SETSIZE"),
                ));
            }
            // SAFETY: `c` is below CPU_SETSIZE, the set's capacity, checked above.
            unsafe { libc::CPU_SET(c, &mut set) };
        }
        Ok(set)
    }

    pub fn allowed(tid: u32) -> io::Result<Vec<usize>> {
        let mut set = cpu_set(&[])?;
        // SAFETY: the call writes at most size_of::<cpu_set_t>() bytes into `set`, which is
        // that large.
        let r = unsafe {
            libc::sched_getaffinity(
                tid as libc::pid_t,
                std::mem::size_of::<libc::cpu_set_t>(),
                &mut set,
            )
        };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: CPU_ISSET reads bit `c` of the set, below its capacity.
        Ok((0..libc::CPU_SETSIZE as usize)
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .collect())
    }

    pub fn set(tid: u32, cpus: &[usize]) -> io::Result<()> {
        let set = cpu_set(cpus)?;
        // SAFETY: the call reads size_of::<cpu_set_t>() bytes of `set`.
        let r = unsafe {
            libc::sched_setaffinity(
                tid as libc::pid_t,
                std::mem::size_of::<libc::cpu_set_t>(),
                &set,
            )
        };
        if r == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    }

    pub fn set_thread(thread: RawPthread, cpus: &[usize]) -> io::Result<()> {
        let set = cpu_set(cpus)?;
        // SAFETY: `thread` comes from a live JoinHandle (the caller's contract: it names a
        // thread that has not been joined); the call reads size_of::<cpu_set_t>() bytes of
        // `set`.
        let r = unsafe {
            libc::pthread_setaffinity_np(thread, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r == 0 {
            Ok(())
        } else {
            Err(io::Error::from_raw_os_error(r))
        }
    }

    pub fn current() -> Option<usize> {
        // SAFETY: sched_getcpu takes no arguments and only returns a number.
        let c = unsafe { libc::sched_getcpu() };
        usize::try_from(c).ok()
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use std::io;
    use std::os::unix::thread::RawPthread;

    fn unsupported<T>() -> io::Result<T> {
        Err(io::Error::from(io::ErrorKind::Unsupported))
    }

    pub fn allowed(_: u32) -> io::Result<Vec<usize>> {
        unsupported()
    }

    pub fn set(_: u32, _: &[usize]) -> io::Result<()> {
        unsupported()
    }

    pub fn set_thread(_: RawPthread, _: &[usize]) -> io::Result<()> {
        unsupported()
    }

    pub fn current() -> Option<usize> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pair_is_the_current_cpu_and_the_next_one_wrapping_around() {
        assert_eq!(pick_pair(&[0, 1], Some(0)), Some((0, 1)));
        assert_eq!(pick_pair(&[0, 1], Some(1)), Some((1, 0)));
        assert_eq!(pick_pair(&[2, 5, 7], Some(7)), Some((7, 2)));
        assert_eq!(pick_pair(&[2, 5, 7], Some(5)), Some((5, 7)));
        // Not running on an allowed CPU (or unknown): the first two.
        assert_eq!(pick_pair(&[2, 5, 7], Some(3)), Some((2, 5)));
        assert_eq!(pick_pair(&[2, 5, 7], None), Some((2, 5)));
        assert_eq!(pick_pair(&[4], Some(4)), None);
        assert_eq!(pick_pair(&[], None), None);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_thread_pinned_to_one_cpu_runs_there_and_can_be_given_its_cpus_back() {
        let all = allowed(0).unwrap();
        assert!(!all.is_empty());
        let cpu = *all.last().unwrap();
        std::thread::spawn(move || {
            set(0, &[cpu]).unwrap();
            assert_eq!(allowed(0).unwrap(), [cpu]);
            assert_eq!(current(), Some(cpu));
            set(0, &all).unwrap();
            assert_eq!(allowed(0).unwrap(), all);
        })
        .join()
        .unwrap();
        assert!(set(0, &[usize::MAX]).is_err());
    }
}
