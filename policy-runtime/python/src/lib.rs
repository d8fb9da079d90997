//! `import vibe_policy`: the policy runtime for Python-driven simulators (SUMO over TraCI, your
//! own loop). Road users are dicts; errors are `ValueError` (bad input, nothing changed),
//! `FileNotFoundError` / `OSError` (files) or `RuntimeError` (ONNX Runtime).
//!
//! ```python
//! import vibe_policy
//! rt = vibe_policy.Runtime("policy.onnx", "scene.geojson")
//! car = {"id": 7, "class": "car", "length": 4.5, "width": 1.8,
//!        "x": -40.0, "y": -2.0, "vx": 8.0, "vy": 0.0, "psi": 0.0, "goal_exit": 3}
//! for s in rt.step(others=[], entering=[car]):
//!     print(s["id"], s["x"], s["y"], s["psi"])   # move it there
//! ```

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Arc;
use vibe_policy::window::Feed;
use vibe_policy::{AgentSpec, Error, GoalSpec, GroundPoint, RoadUser, RoadUserClass, State};
use vibe_sim::record::Recording;

fn py_err(e: Error) -> PyErr {
    let message = e.to_string();
    let missing = |p: &std::path::Path| !p.exists();
    match e {
        Error::File { path, .. } if missing(&path) => PyFileNotFoundError::new_err(message),
        Error::Format(f) if missing(&f.location.file) => PyFileNotFoundError::new_err(message),
        Error::File { .. } => PyOSError::new_err(message),
        Error::Format(_) | Error::Window(_) | Error::World(_) | Error::Sim(_) => PyValueError::new_err(message),
        Error::Onnx(_) => PyRuntimeError::new_err(message),
    }
}

fn bad(what: &str, key: &str, e: impl Into<PyErr>) -> PyErr {
    PyValueError::new_err(format!("{what}: `{key}`: {}", e.into()))
}

fn item<'py, T>(d: &Bound<'py, PyDict>, key: &str, what: &str) -> PyResult<T>
where
    T: for<'a> FromPyObject<'a, 'py>,
    for<'a> <T as FromPyObject<'a, 'py>>::Error: Into<PyErr>,
{
    match d.get_item(key)? {
        Some(v) => v.extract::<T>().map_err(|e| bad(what, key, e)),
        None => Err(PyValueError::new_err(format!("{what}: no `{key}`"))),
    }
}

fn optional<'py, T>(d: &Bound<'py, PyDict>, key: &str, what: &str) -> PyResult<Option<T>>
where
    T: for<'a> FromPyObject<'a, 'py>,
    for<'a> <T as FromPyObject<'a, 'py>>::Error: Into<PyErr>,
{
    match d.get_item(key)? {
        Some(v) if !v.is_none() => Ok(Some(v.extract::<T>().map_err(|e| bad(what, key, e))?)),
        _ => Ok(None),
    }
}

fn user(d: &Bound<'_, PyDict>) -> PyResult<RoadUser> {
    let id: u64 = item(d, "id", "road user")?;
    let what = format!("road user {id}");
    let class: String = item(d, "class", &what)?;
    let class: RoadUserClass = class.parse().map_err(|e| PyValueError::new_err(format!("{what}: `class`: {e}")))?;
    let f = |k: &str| item::<f64>(d, k, &what);
    let state = State { x: f("x")?, y: f("y")?, vx: f("vx")?, vy: f("vy")?, psi: f("psi")? };
    Ok(RoadUser { id, class, length: f("length")?, width: f("width")?, state })
}

fn spec(d: &Bound<'_, PyDict>) -> PyResult<AgentSpec> {
    let user = user(d)?;
    let what = format!("agent {}", user.id);
    let goal = match (optional::<u32>(d, "goal_exit", &what)?, optional::<(f64, f64)>(d, "goal_point", &what)?) {
        (Some(e), None) => GoalSpec::Exit(e),
        (None, Some((x, y))) => GoalSpec::Point(GroundPoint::new(x, y)),
        _ => return Err(PyValueError::new_err(format!("{what}: give exactly one of `goal_exit` and `goal_point`"))),
    };
    Ok(AgentSpec { user, goal, reach_m: optional(d, "reach_m", &what)?, pace: optional(d, "pace", &what)? })
}

fn user_dict<'py>(py: Python<'py>, u: &RoadUser) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", u.id)?;
    d.set_item("class", u.class.name())?;
    d.set_item("length", u.length)?;
    d.set_item("width", u.width)?;
    let s = &u.state;
    for (k, v) in [("x", s.x), ("y", s.y), ("vx", s.vx), ("vy", s.vy), ("psi", s.psi)] {
        d.set_item(k, v)?;
    }
    Ok(d)
}

fn spec_dict<'py>(py: Python<'py>, a: &AgentSpec) -> PyResult<Bound<'py, PyDict>> {
    let d = user_dict(py, &a.user)?;
    match a.goal {
        GoalSpec::Exit(e) => d.set_item("goal_exit", e)?,
        GoalSpec::Point(p) => d.set_item("goal_point", (p.x, p.y))?,
    }
    d.set_item("reach_m", a.reach_m)?;
    d.set_item("pace", a.pace)?;
    Ok(d)
}

/// A recorded window fed to a simulator loop by the rules `vibe-policy rollout` (and
/// `vibe-train rollout`) drive it by: every vehicle enters at its first row in the window (those
/// present at its start at once), pedestrians and others are replayed, a driven vehicle leaves
/// after its last row or where it reaches its goal (tell the window with `arrived`).
#[pyclass(unsendable, module = "vibe_policy")]
struct Window {
    feed: Feed<Arc<Recording>>,
}

#[pymethods]
impl Window {
    /// Read a window (trajectory CSV) for `runtime`'s scene.
    #[new]
    fn new(path: PathBuf, runtime: &Runtime) -> PyResult<Self> {
        let rec = vibe_policy::window::read_window(&path, &runtime.rt).map_err(py_err)?;
        Ok(Self { feed: Feed::new(Arc::new(rec)) })
    }

    /// The window's first and last frames.
    #[getter]
    fn frames(&self) -> (u32, u32) {
        self.feed.frames()
    }

    /// The next frame as a dict, or None after the last: `frame`; `ended` (ids of driven
    /// vehicles whose recording ended: they leave now); `others` (road users to move as
    /// recorded, as dicts `Runtime.step` takes); `entering` (vehicles the policy drives from now
    /// on); `rows` (every road user's row: track_id, frame_id, timestamp_ms, agent_type, x, y,
    /// vx, vy, psi_rad, length, width, controlled; driven ones where the loop last said they are).
    fn frame<'py>(&mut self, py: Python<'py>, runtime: &Runtime) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(fr) = self.feed.frame(&runtime.rt) else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("frame", fr.frame)?;
        d.set_item("ended", fr.ended.clone())?;
        d.set_item("others", fr.others.iter().map(|u| user_dict(py, u)).collect::<PyResult<Vec<_>>>()?)?;
        d.set_item("entering", fr.entering.iter().map(|a| spec_dict(py, a)).collect::<PyResult<Vec<_>>>()?)?;
        let rows = fr
            .rows
            .iter()
            .map(|(p, c)| {
                let r = PyDict::new(py);
                r.set_item("track_id", p.track_id)?;
                r.set_item("frame_id", p.frame_id)?;
                r.set_item("timestamp_ms", p.timestamp_ms)?;
                r.set_item("agent_type", p.agent_type.name())?;
                for (k, v) in [("x", p.x), ("y", p.y), ("vx", p.vx), ("vy", p.vy), ("psi_rad", p.psi_rad)] {
                    r.set_item(k, v)?;
                }
                r.set_item("length", p.length)?;
                r.set_item("width", p.width)?;
                r.set_item("controlled", *c)?;
                Ok(r)
            })
            .collect::<PyResult<Vec<_>>>()?;
        d.set_item("rows", rows)?;
        Ok(Some(d))
    }

    /// Driven vehicle `id` is now at this state (after a step, or where the simulator put it).
    fn moved(&mut self, id: u64, x: f64, y: f64, vx: f64, vy: f64, psi: f64) {
        self.feed.moved(id, State { x, y, vx, vy, psi });
    }

    /// Driven vehicle `id` reached its goal and leaves from the next frame on.
    fn arrived(&mut self, id: u64) {
        self.feed.arrived(id);
    }

    /// Vehicles handed to the policy so far.
    #[getter]
    fn driven(&self) -> usize {
        self.feed.driven_total
    }
}

/// An exported policy driving agents in a scene.
#[pyclass(unsendable, module = "vibe_policy")]
struct Runtime {
    rt: vibe_policy::Runtime,
}

#[pymethods]
impl Runtime {
    /// Load `policy` (policy.onnx, its policy.json beside it) for `scene` (GeoJSON).
    #[new]
    #[pyo3(signature = (policy, scene, threads = 1))]
    fn new(policy: PathBuf, scene: PathBuf, threads: usize) -> PyResult<Self> {
        Ok(Self { rt: vibe_policy::Runtime::load_with_threads(&policy, &scene, threads).map_err(py_err)? })
    }

    /// Seconds per step.
    #[getter]
    fn dt(&self) -> f64 {
        self.rt.dt()
    }

    /// The scene's exit ids (the goal exits an agent can have).
    #[getter]
    fn exit_ids(&self) -> Vec<u32> {
        self.rt.sidecar().layout.exit_ids.clone()
    }

    /// The goal and reach of a trip that ends at (x, y), by training's rule:
    /// `({"goal_exit": id} or {"goal_point": (x, y)}, reach_m)`.
    fn goal_of_end<'py>(&self, py: Python<'py>, x: f64, y: f64) -> PyResult<(Bound<'py, PyDict>, f64)> {
        let (goal, reach) = self.rt.goal_of_end(GroundPoint::new(x, y));
        let d = PyDict::new(py);
        match goal {
            GoalSpec::Exit(e) => d.set_item("goal_exit", e)?,
            GoalSpec::Point(p) => d.set_item("goal_point", (p.x, p.y))?,
        }
        Ok((d, reach))
    }

    /// One step: `others` the road users the simulator moves itself (dicts with id, class,
    /// length, width, x, y, vx, vy, psi), `entering` the ones the policy drives from now on (the
    /// same keys, and `goal_exit` or `goal_point`, optionally `reach_m` and `pace`). Returns one
    /// dict per driven agent: id, entered, collided, offroad, at_goal, forward, left, and its state
    /// one step later (x, y, vx, vy, psi).
    #[pyo3(signature = (others, entering = Vec::new()))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        others: Vec<Bound<'py, PyDict>>,
        entering: Vec<Bound<'py, PyDict>>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let others: Vec<RoadUser> = others.iter().map(user).collect::<PyResult<_>>()?;
        let entering: Vec<AgentSpec> = entering.iter().map(spec).collect::<PyResult<_>>()?;
        let steps = self.rt.step(&others, &entering).map_err(py_err)?;
        steps
            .iter()
            .map(|s| {
                let d = PyDict::new(py);
                d.set_item("id", s.id)?;
                d.set_item("entered", s.entered)?;
                d.set_item("collided", s.sensed.collided)?;
                d.set_item("offroad", s.sensed.offroad)?;
                d.set_item("at_goal", s.sensed.goal)?;
                d.set_item("forward", s.action[0])?;
                d.set_item("left", s.action[1])?;
                let st = &s.state;
                for (k, v) in [("x", st.x), ("y", st.y), ("vx", st.vx), ("vy", st.vy), ("psi", st.psi)] {
                    d.set_item(k, v)?;
                }
                Ok(d)
            })
            .collect()
    }

    /// Put agent `id` at a state before the next step (where the simulator really put it).
    fn place(&mut self, id: u64, x: f64, y: f64, vx: f64, vy: f64, psi: f64) -> PyResult<()> {
        self.rt.place(id, State { x, y, vx, vy, psi }).map_err(py_err)
    }

    /// Stop driving agent `id` from the next step on; False when it was not driven.
    fn remove(&mut self, id: u64) -> bool {
        self.rt.remove(id).is_some()
    }

    /// The ids of the agents driven now.
    fn agents(&self) -> Vec<u64> {
        self.rt.agents().map(|(id, _)| id).collect()
    }
}

/// The policy runtime of vibe for Python.
#[pymodule]
#[pyo3(name = "vibe_policy")]
fn vibe_policy_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Runtime>()?;
    m.add_class::<Window>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
