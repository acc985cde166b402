//! A C interface to the planner's scenario, validity checker and goal, so that OMPL's planners
//! (bench/ompl/ompl_bench.cpp) solve exactly the problem ours solves: the same shapes, rooms,
//! margins, speed bound and goal, checked by the same code.
//!
//! Handles are used from one thread at a time (OMPL's planners are single-threaded here).

use planner::scenario::Scenario;
use planner::validity::Checker;
use region::shapes::{Config, MAX_DOF};
use std::ffi::{CStr, CString, c_char};
use std::path::Path;

/// A loaded scenario and its checker.
pub struct Handle {
    scenario: Scenario,
    checker: Checker,
}

fn config(p: *const f64, dof: usize) -> Config {
    let mut q = [0.0; MAX_DOF];
    // SAFETY: the caller passes `dof` readable doubles (the C header says so).
    unsafe { q[..dof].copy_from_slice(std::slice::from_raw_parts(p, dof)) };
    q
}

fn write(out: *mut f64, values: &[f64]) {
    // SAFETY: the caller passes room for `values.len()` doubles.
    unsafe { std::slice::from_raw_parts_mut(out, values.len()).copy_from_slice(values) };
}

/// Loads a scenario file; null on failure, with the reason written to `error` (up to `len`
/// bytes, NUL-terminated).
///
/// # Safety
/// `path` is a NUL-terminated string; `error` has room for `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_load(
    path: *const c_char,
    error: *mut c_char,
    len: usize,
) -> *mut Handle {
    // SAFETY: the caller passes a NUL-terminated string.
    let path = unsafe { CStr::from_ptr(path) }
        .to_string_lossy()
        .into_owned();
    match Scenario::load(Path::new(&path)) {
        Ok(scenario) => {
            let checker = Checker::new(&scenario);
            Box::into_raw(Box::new(Handle { scenario, checker }))
        }
        Err(e) => {
            let msg = CString::new(e.to_string().replace('\0', " ")).unwrap_or_default();
            let bytes = msg.as_bytes_with_nul();
            let n = bytes.len().min(len);
            if n > 0 {
                // SAFETY: the caller passes room for `len` bytes; the last one is set to NUL.
                unsafe {
                    std::ptr::copy_nonoverlapping(bytes.as_ptr().cast(), error, n);
                    *error.add(n - 1) = 0;
                }
            }
            std::ptr::null_mut()
        }
    }
}

/// Frees a handle.
///
/// # Safety
/// `h` came from `pmt_load` and is not used afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_free(h: *mut Handle) {
    if !h.is_null() {
        // SAFETY: from Box::into_raw in pmt_load.
        drop(unsafe { Box::from_raw(h) });
    }
}

/// Number of shape parameters.
///
/// # Safety
/// `h` is a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_dof(h: *const Handle) -> usize {
    // SAFETY: a live handle.
    unsafe { &*h }.scenario.shape.model.dof()
}

/// Writes, for each of the `dof` parameters: lower, upper bound, v_max, u_max (4 × dof
/// doubles, in that order by blocks), then the start (dof doubles).
///
/// # Safety
/// `h` is a live handle; `out` has room for 5 × dof doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_limits(h: *const Handle, out: *mut f64) {
    // SAFETY: a live handle.
    let sc = &unsafe { &*h }.scenario;
    let dof = sc.shape.model.dof();
    let mut v = Vec::with_capacity(5 * dof);
    for a in [
        &sc.shape.lower,
        &sc.shape.upper,
        &sc.v_max,
        &sc.u_max,
        &sc.start,
    ] {
        v.extend_from_slice(&a[..dof]);
    }
    write(out, &v);
}

/// Writes the arena (x_min, y_min, x_max, y_max).
///
/// # Safety
/// `h` is a live handle; `out` has room for 4 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_arena(h: *const Handle, out: *mut f64) {
    // SAFETY: a live handle.
    let a = unsafe { &*h }.scenario.arena;
    write(out, &[a.min[0], a.min[1], a.max[0], a.max[1]]);
}

/// Whether the state (q, q̇) is valid: parameters and rates in bounds, the motion bound at q
/// within what the robots can follow (the planner's `MotionLimit`), and q free (margin kept, nothing enclosed, turning radius).
///
/// # Safety
/// `h` is a live handle; `q` and `qd` hold dof doubles each.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_state_valid(h: *mut Handle, q: *const f64, qd: *const f64) -> bool {
    // SAFETY: a live handle, used from one thread.
    let h = unsafe { &mut *h };
    let sc = &h.scenario;
    let model = sc.shape.model;
    let dof = model.dof();
    let (q, qd) = (config(q, dof), config(qd, dof));
    let rate = qd.map(f64::abs);
    if !h.checker.in_bounds(&q)
        || (0..dof).any(|j| rate[j] > sc.v_max[j])
        || !h.checker.motion().allows(&q, &q, &rate)
    {
        return false;
    }
    h.checker.check_config(&q).is_ok()
}

/// Distance of q from the goal beyond its tolerance (m): ≤ 0 when q meets the goal (its
/// velocity is left free, as OMPL's goal regions do).
///
/// # Safety
/// `h` is a live handle; `q` holds dof doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_goal_gap(h: *const Handle, q: *const f64) -> f64 {
    // SAFETY: a live handle.
    let sc = &unsafe { &*h }.scenario;
    let model = sc.shape.model;
    let q = config(q, model.dof());
    if sc.goal.contains(&model, &q) {
        return 0.0;
    }
    let d = sc.goal.distance(&model, &q);
    let tol = if sc.goal.centroid.is_some() {
        sc.goal.tolerance
    } else {
        0.0
    };
    // Coordinates outside their goal count as a small positive gap.
    (d - tol).max(1e-9)
}

/// Writes the centroid of q (2 doubles): KPIECE's projection.
///
/// # Safety
/// `h` is a live handle; `q` holds dof doubles; `out` has room for 2.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_centroid(h: *const Handle, q: *const f64, out: *mut f64) {
    // SAFETY: a live handle.
    let model = unsafe { &*h }.scenario.shape.model;
    let c = model.centroid(&config(q, model.dof()));
    write(out, &[c.x, c.y]);
}

/// Configuration validity checks done so far.
///
/// # Safety
/// `h` is a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pmt_checks(h: *const Handle) -> u64 {
    // SAFETY: a live handle.
    unsafe { &*h }.checker.stats.configurations
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_c_interface_loads_checks_and_reports_errors() {
        let path = CString::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../scenarios/epuck_lab.toml"
        ))
        .unwrap();
        let mut err = [0 as c_char; 256];
        // SAFETY: valid strings and buffers.
        unsafe {
            let h = pmt_load(path.as_ptr(), err.as_mut_ptr(), err.len());
            assert!(!h.is_null());
            assert_eq!(pmt_dof(h), 4);
            let mut lim = [0.0; 20];
            pmt_limits(h, lim.as_mut_ptr());
            let start = &lim[16..20];
            assert_eq!(start, &[0.138, 0.3, 0.4, 0.0]);
            let rest = [0.0; 4];
            assert!(pmt_state_valid(h, start.as_ptr(), rest.as_ptr()));
            // Rates above v_max are invalid.
            let fast = [0.0, 0.5, 0.0, 0.0];
            assert!(!pmt_state_valid(h, start.as_ptr(), fast.as_ptr()));
            // Inside the south wall.
            let wall = [0.138, 0.75, 0.25, 0.0];
            assert!(!pmt_state_valid(h, wall.as_ptr(), rest.as_ptr()));
            let goal = [0.138, 1.2, 0.85, 0.0];
            assert_eq!(pmt_goal_gap(h, goal.as_ptr()), 0.0);
            assert!(pmt_goal_gap(h, start.as_ptr()) > 0.5);
            assert!(pmt_checks(h) >= 2);
            pmt_free(h);
            let bad = CString::new("/nonexistent.toml").unwrap();
            assert!(pmt_load(bad.as_ptr(), err.as_mut_ptr(), err.len()).is_null());
            let msg = CStr::from_ptr(err.as_ptr()).to_string_lossy();
            assert!(msg.contains("/nonexistent.toml"), "{msg}");
        }
    }
}
