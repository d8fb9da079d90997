//! The C ABI, for C, C++ and C# engines (CARLA, Unity, Unreal): an opaque handle, plain structs,
//! and a status code from every call; never a panic or an abort across the boundary. The header
//! is `policy-runtime/include/vibe_policy.h` (cbindgen writes it from this file; a test keeps it
//! current). Link `libvibe_policy.so` (or the static `libvibe_policy.a`); ONNX Runtime is loaded
//! at run time (`ORT_DYLIB_PATH`, see `vibe-ort`).
//!
//! ```c
//! VibePolicy *p = vibe_policy_load("policy.onnx", "scene.geojson", 1);
//! if (!p) { char m[512]; vibe_policy_last_error(m, sizeof m); fprintf(stderr, "%s\n", m); }
//! VibeAgentStep out[64]; size_t n = 0;
//! int rc = vibe_policy_step(p, others, n_others, entering, n_entering, out, 64, &n);
//! /* move out[i].id to (out[i].x, out[i].y) with heading out[i].psi */
//! vibe_policy_free(p);
//! ```

use crate::{AgentSpec, Error, GoalSpec, GroundPoint, RoadUser, RoadUserClass, Runtime, State};
use std::cell::RefCell;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

/// Success.
pub const VIBE_OK: i32 = 0;
/// A null pointer, a path that is not UTF-8, an unknown class code or goal kind.
pub const VIBE_INVALID_ARGUMENT: i32 = 1;
/// A file could not be read or is not what it should be (policy, sidecar, scene).
pub const VIBE_FILE: i32 = 2;
/// ONNX Runtime could not load or run the network.
pub const VIBE_ONNX: i32 = 3;
/// The world refused a frame, an agent or an action (a duplicate id, a NaN, an unknown exit);
/// nothing was changed.
pub const VIBE_REFUSED: i32 = 4;
/// The output buffer is too small: `*out_len` says how many entries are needed.
pub const VIBE_BUFFER_TOO_SMALL: i32 = 5;
/// A bug inside the runtime (a caught panic); the handle should be freed.
pub const VIBE_INTERNAL: i32 = 6;

/// The goal is an exit of the scene (`goal_exit`).
pub const VIBE_GOAL_EXIT: i32 = 0;
/// The goal is a point (`goal_x`, `goal_y`).
pub const VIBE_GOAL_POINT: i32 = 1;

/// A runtime: one policy on one scene.
pub struct VibePolicy {
    rt: Runtime,
    others: Vec<RoadUser>,
    entering: Vec<AgentSpec>,
}

/// A road user as the simulator has it now. Class codes: 0 car, 1 bus, 2 truck, 3 pedestrian,
/// 4 bicycle. Metres, metres per second, radians (heading counter-clockwise from +x), in the
/// scene's frame.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct VibeRoadUser {
    /// Unique among the road users and agents of a step.
    pub id: u64,
    /// 0 car, 1 bus, 2 truck, 3 pedestrian, 4 bicycle.
    pub class_code: u8,
    /// Box length, metres.
    pub length: f64,
    /// Box width, metres.
    pub width: f64,
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Velocity, metres per second.
    pub vx: f64,
    /// Velocity, metres per second.
    pub vy: f64,
    /// Heading, radians counter-clockwise from +x.
    pub psi: f64,
}

/// A road user handed to the policy. `goal_kind` is [`VIBE_GOAL_EXIT`] (then `goal_exit` is the
/// exit id) or [`VIBE_GOAL_POINT`] (then `goal_x`, `goal_y`). `reach_m` and `pace_mps` may be NaN
/// for the sidecar's defaults.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct VibeAgentSpec {
    /// The road user now.
    pub user: VibeRoadUser,
    /// `VIBE_GOAL_EXIT` or `VIBE_GOAL_POINT`.
    pub goal_kind: i32,
    /// The goal exit's id (`VIBE_GOAL_EXIT`).
    pub goal_exit: u32,
    /// The goal point (`VIBE_GOAL_POINT`), metres.
    pub goal_x: f64,
    /// The goal point (`VIBE_GOAL_POINT`), metres.
    pub goal_y: f64,
    /// The goal counts as reached within this distance, metres (NaN: the sidecar's goal radius).
    pub reach_m: f64,
    /// The mean speed it should keep to its goal, m/s (NaN: the sidecar's default).
    pub pace_mps: f64,
}

/// One driven agent after a step: the action it took and its state one step later. The flags
/// (0 or 1) are the checks where its previous action took it; all 0 for an agent that entered
/// in this step (`entered` 1).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct VibeAgentStep {
    /// The agent's id.
    pub id: u64,
    /// 1: it entered in this step.
    pub entered: u8,
    /// 1: its box overlapped another road user's where its last action took it.
    pub collided: u8,
    /// 1: it (a vehicle) was off-road there.
    pub offroad: u8,
    /// 1: it was within reach of its goal there.
    pub at_goal: u8,
    /// The action: metres along its heading.
    pub forward: f64,
    /// The action: metres to its left.
    pub left: f64,
    /// Its position one step later, metres: move it there.
    pub x: f64,
    /// Its position one step later, metres.
    pub y: f64,
    /// Its velocity one step later, metres per second.
    pub vx: f64,
    /// Its velocity one step later, metres per second.
    pub vy: f64,
    /// Its heading one step later, radians.
    pub psi: f64,
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

fn set_error(message: String) {
    LAST_ERROR.with(|e| *e.borrow_mut() = message);
}

fn code_of(e: &Error) -> i32 {
    match e {
        Error::File { .. } | Error::Format(_) | Error::Window(_) => VIBE_FILE,
        Error::Onnx(_) => VIBE_ONNX,
        Error::World(_) | Error::Sim(_) => VIBE_REFUSED,
    }
}

/// Run `f`, turning an error or a panic into a status code and the thread's last error.
fn guard(f: impl FnOnce() -> Result<i32, (i32, String)>) -> i32 {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(code)) => code,
        Ok(Err((code, message))) => {
            set_error(message);
            code
        }
        Err(_) => {
            set_error("internal error in vibe-policy (a panic was caught); please report it".into());
            VIBE_INTERNAL
        }
    }
}

fn invalid(message: impl Into<String>) -> (i32, String) {
    (VIBE_INVALID_ARGUMENT, message.into())
}

fn failed(e: Error) -> (i32, String) {
    (code_of(&e), e.to_string())
}

/// # Safety
/// `p` is null or a NUL-terminated string.
unsafe fn path<'a>(p: *const c_char, what: &str) -> Result<&'a Path, (i32, String)> {
    if p.is_null() {
        return Err(invalid(format!("{what}: null pointer")));
    }
    // SAFETY: the caller passes a NUL-terminated string.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str().map(Path::new).map_err(|_| invalid(format!("{what}: not UTF-8")))
}

/// # Safety
/// `p` is null only when `n` is 0, else it points at `n` valid `T`s.
unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Result<&'a [T], (i32, String)> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(invalid(format!("{what}: null pointer for {n} entries")));
    }
    // SAFETY: the caller passes `n` valid entries.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

fn user(u: &VibeRoadUser) -> Result<RoadUser, (i32, String)> {
    let class = RoadUserClass::from_code(i64::from(u.class_code))
        .ok_or_else(|| invalid(format!("road user {}: unknown class code {}", u.id, u.class_code)))?;
    Ok(RoadUser {
        id: u.id,
        class,
        length: u.length,
        width: u.width,
        state: State { x: u.x, y: u.y, vx: u.vx, vy: u.vy, psi: u.psi },
    })
}

fn spec(a: &VibeAgentSpec) -> Result<AgentSpec, (i32, String)> {
    let goal = match a.goal_kind {
        VIBE_GOAL_EXIT => GoalSpec::Exit(a.goal_exit),
        VIBE_GOAL_POINT => GoalSpec::Point(GroundPoint::new(a.goal_x, a.goal_y)),
        k => return Err(invalid(format!("agent {}: unknown goal_kind {k} (0 exit, 1 point)", a.user.id))),
    };
    let opt = |v: f64| (!v.is_nan()).then_some(v);
    Ok(AgentSpec { user: user(&a.user)?, goal, reach_m: opt(a.reach_m), pace: opt(a.pace_mps) })
}

/// Load `policy_onnx` (its `.json` sidecar beside it) for `scene_geojson`, with `threads` ONNX
/// Runtime threads (at least 1). Null on failure: [`vibe_policy_last_error`] says why.
///
/// # Safety
/// Both paths are null or NUL-terminated strings.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_load(
    policy_onnx: *const c_char,
    scene_geojson: *const c_char,
    threads: i32,
) -> *mut VibePolicy {
    let mut made = None;
    let code = guard(|| {
        // SAFETY: as the function's contract.
        let (policy, scene) = unsafe { (path(policy_onnx, "policy_onnx")?, path(scene_geojson, "scene_geojson")?) };
        let rt = Runtime::load_with_threads(policy, scene, threads.max(1) as usize).map_err(failed)?;
        made = Some(Box::new(VibePolicy { rt, others: Vec::new(), entering: Vec::new() }));
        Ok(VIBE_OK)
    });
    match (code, made) {
        (VIBE_OK, Some(p)) => Box::into_raw(p),
        _ => std::ptr::null_mut(),
    }
}

/// Free a runtime (null is allowed).
///
/// # Safety
/// `policy` is null or a handle from [`vibe_policy_load`] not freed before.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_free(policy: *mut VibePolicy) {
    if !policy.is_null() {
        // SAFETY: a handle from `vibe_policy_load`, freed once.
        let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(policy) })));
    }
}

/// Seconds per step (the policy's `dt`); NaN for a null handle.
///
/// # Safety
/// `policy` is null or a live handle.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_dt(policy: *const VibePolicy) -> f64 {
    // SAFETY: null or a live handle.
    match unsafe { policy.as_ref() } {
        Some(p) => p.rt.dt(),
        None => f64::NAN,
    }
}

/// One step (see `Runtime::step`): `others` are the road users the simulator moves itself, as
/// they are now; `entering` the ones the policy drives from now on. Writes every driven agent's
/// step into `out` (up to `out_capacity`) and their number into `*out_len`. With
/// [`VIBE_BUFFER_TOO_SMALL`] nothing was stepped and `*out_len` is the capacity needed.
///
/// # Safety
/// `policy` is a live handle; each array is null only with a count of 0, else holds that many
/// entries; `out_len` is valid.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_step(
    policy: *mut VibePolicy,
    others: *const VibeRoadUser,
    n_others: usize,
    entering: *const VibeAgentSpec,
    n_entering: usize,
    out: *mut VibeAgentStep,
    out_capacity: usize,
    out_len: *mut usize,
) -> i32 {
    guard(|| {
        // SAFETY: as the function's contract.
        let p = unsafe { policy.as_mut() }.ok_or_else(|| invalid("policy: null handle"))?;
        let out_len = unsafe { out_len.as_mut() }.ok_or_else(|| invalid("out_len: null pointer"))?;
        let (o, e) = unsafe { (slice(others, n_others, "others")?, slice(entering, n_entering, "entering")?) };
        let need = p.rt.agents().count() + e.len();
        if need > out_capacity || (need > 0 && out.is_null()) {
            *out_len = need;
            return Ok(VIBE_BUFFER_TOO_SMALL);
        }
        p.others.clear();
        for u in o {
            p.others.push(user(u)?);
        }
        p.entering.clear();
        for a in e {
            p.entering.push(spec(a)?);
        }
        let steps = p.rt.step(&p.others, &p.entering).map_err(failed)?;
        // at most `need` (agents leaving now are gone): within the capacity checked above
        for (i, s) in steps.iter().enumerate() {
            let st = &s.state;
            let row = VibeAgentStep {
                id: s.id,
                entered: s.entered.into(),
                collided: s.sensed.collided.into(),
                offroad: s.sensed.offroad.into(),
                at_goal: s.sensed.goal.into(),
                forward: s.action[0],
                left: s.action[1],
                x: st.x,
                y: st.y,
                vx: st.vx,
                vy: st.vy,
                psi: st.psi,
            };
            // SAFETY: `i < steps.len() <= need <= out_capacity` entries of `out` are valid.
            unsafe { out.add(i).write(row) };
        }
        *out_len = steps.len();
        Ok(VIBE_OK)
    })
}

/// Stop driving agent `id` from the next step on. [`VIBE_REFUSED`] when it is not driven.
///
/// # Safety
/// `policy` is a live handle.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_remove(policy: *mut VibePolicy, id: u64) -> i32 {
    guard(|| {
        // SAFETY: a live handle.
        let p = unsafe { policy.as_mut() }.ok_or_else(|| invalid("policy: null handle"))?;
        match p.rt.remove(id) {
            Some(_) => Ok(VIBE_OK),
            None => Err((VIBE_REFUSED, format!("agent {id} is not driven by the policy"))),
        }
    })
}

/// Put agent `id` at a state before the next step (where the simulator really put it).
///
/// # Safety
/// `policy` is a live handle.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_place(
    policy: *mut VibePolicy,
    id: u64,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    psi: f64,
) -> i32 {
    guard(|| {
        // SAFETY: a live handle.
        let p = unsafe { policy.as_mut() }.ok_or_else(|| invalid("policy: null handle"))?;
        p.rt.place(id, State { x, y, vx, vy, psi }).map_err(failed)?;
        Ok(VIBE_OK)
    })
}

/// Copy this thread's last error message into `buf` (NUL-terminated, cut to `len - 1` bytes);
/// returns the message's full length in bytes (0: no error yet).
///
/// # Safety
/// `buf` is null (then only the length is returned) or holds `len` bytes.
#[no_mangle]
pub unsafe extern "C" fn vibe_policy_last_error(buf: *mut c_char, len: usize) -> usize {
    LAST_ERROR.with(|e| {
        let e = e.borrow();
        if !buf.is_null() && len > 0 {
            let mut n = e.len().min(len - 1);
            while !e.is_char_boundary(n) {
                n -= 1;
            }
            // SAFETY: `buf` holds `len` > n bytes.
            unsafe {
                std::ptr::copy_nonoverlapping(e.as_ptr().cast::<c_char>(), buf, n);
                buf.add(n).write(0);
            }
        }
        e.len()
    })
}
