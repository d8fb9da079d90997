//! `vibe-policy`: run an exported vibe policy inside your own simulator.
//!
//! An exported policy is `policy.onnx` and its sidecar `policy.json`. The network alone is not
//! enough: its observation is a pseudo-LiDAR against the scene's road, crosswalks and the other
//! road users, plus goal, route, pace and path-ahead features, and the action is a displacement
//! under a motion model. [`Runtime`] carries exactly the trainer's code for all of that (the
//! `vibe-sim` crate, which the trainer's simulator runs too), and ONNX Runtime for the network,
//! so a simulator only says where its road users are:
//!
//! ```no_run
//! use vibe_policy::{AgentSpec, GoalSpec, RoadUser, RoadUserClass, Runtime, State};
//! # fn main() -> Result<(), vibe_policy::Error> {
//! let mut rt = Runtime::load("policy.onnx".as_ref(), "scene.geojson".as_ref())?;
//! let car = RoadUser {
//!     id: 7,
//!     class: RoadUserClass::Car,
//!     length: 4.5,
//!     width: 1.8,
//!     state: State { x: -40.0, y: -2.0, vx: 8.0, vy: 0.0, psi: 0.0 },
//! };
//! let enter = [AgentSpec { user: car, goal: GoalSpec::Exit(3), reach_m: None, pace: None }];
//! let pedestrians: Vec<RoadUser> = Vec::new(); // everyone the simulator keeps moving itself
//! let steps = rt.step(&pedestrians, &enter)?; // car 7 is now driven by the policy
//! for s in steps {
//!     println!("agent {} -> ({:.2}, {:.2})", s.id, s.state.x, s.state.y); // move it there
//! }
//! # Ok(()) }
//! ```
//!
//! Every call of [`Runtime::step`] is one step of the policy's `dt` (the sidecar's `dt_s`):
//! give it the road users it does not drive as they are now, and the ones it should start
//! driving; it returns each driven agent's action and its state one step later.
//! [`window`] drives a recorded window the way `vibe-train rollout` does (and is checked to give
//! the same trajectories); [`ffi`] is the C ABI.

#![warn(missing_docs)]

pub mod bench;
pub mod cli;
pub mod ffi;
pub mod window;

use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use vibe_shared::{GroundPoint, RoadUserClass};
pub use vibe_sim::obs::{ObsLayout, SimRules};
pub use vibe_sim::record::State;
use vibe_sim::routes::{Routes, RoutesFile};
use vibe_sim::world::open::OpenWorld;
pub use vibe_sim::world::open::{AgentSpec, GoalSpec, OpenError, RoadUser};
use vibe_sim::world::SceneIndex;
pub use vibe_sim::world::Sensed;

/// The observation layout versions this runtime drives.
pub const LAYOUT_VERSIONS: std::ops::RangeInclusive<u32> = 1..=vibe_sim::obs::LAYOUT_VERSION;

/// Why a policy could not be loaded or stepped. The message names the file, key or agent.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or is not what it should be.
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file in one of the shared formats is malformed or unreadable (the message names the
    /// file, line and field).
    #[error(transparent)]
    Format(#[from] vibe_shared::FormatError),
    /// ONNX Runtime could not load or run the network.
    #[error("ONNX Runtime: {0}")]
    Onnx(String),
    /// A frame, agent or action the world refused (nothing was changed).
    #[error(transparent)]
    World(#[from] OpenError),
    /// A window file that is not a recording (names the file, track and frame).
    #[error(transparent)]
    Window(#[from] vibe_sim::world::WindowError),
    /// The trainer's recording world refused a reset or step (the benchmark's baseline).
    #[error(transparent)]
    Sim(#[from] vibe_sim::world::SimError),
}

impl Error {
    fn file(path: &Path, message: impl Into<String>) -> Self {
        Error::File { path: path.to_path_buf(), message: message.into() }
    }
}

/// What a runtime reads from an exported policy's sidecar (`policy.json`).
#[derive(Debug, Clone)]
pub struct Sidecar {
    /// The observation layout (the sidecar's `layout`).
    pub layout: ObsLayout,
    /// The route prototypes of the route waypoints (`routes`; none for a layout without them).
    pub routes: Routes,
    /// The goal and off-road rules (`simulator`).
    pub rules: SimRules,
    /// The network's input and output names (`onnx.input`, `onnx.output`).
    pub input: String,
    /// See `input`.
    pub output: String,
    /// `layout_version`.
    pub version: u32,
    /// `training.algorithm`, for messages.
    pub algorithm: String,
}

impl Sidecar {
    /// Parse sidecar text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, Error> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| Error::file(path, format!("not a JSON sidecar: {e}")))?;
        let key = |k: &str| v.get(k).ok_or_else(|| Error::file(path, format!("no `{k}` key")));
        if v.get("format").and_then(|f| f.as_str()) != Some("vibe policy") {
            return Err(Error::file(path, "not a vibe policy sidecar (its `format` is not \"vibe policy\")"));
        }
        let version = key("layout_version")?.as_u64().unwrap_or(0) as u32;
        if !LAYOUT_VERSIONS.contains(&version) {
            return Err(Error::file(
                path,
                format!(
                    "layout_version {version}: this runtime drives versions {LAYOUT_VERSIONS:?}; update vibe-policy"
                ),
            ));
        }
        let old = "exported by a vibe-train without the machine-readable layout: export it again (vibe-train export)";
        let layout: ObsLayout = serde_json::from_value(v.get("layout").cloned().ok_or_else(|| Error::file(path, old))?)
            .map_err(|e| Error::file(path, format!("`layout`: {e}")))?;
        let rules: SimRules =
            serde_json::from_value(v.get("simulator").cloned().ok_or_else(|| Error::file(path, old))?)
                .map_err(|e| Error::file(path, format!("`simulator`: {e}")))?;
        let length = key("observation")?.get("length").and_then(|l| l.as_u64());
        if length != Some(layout.len() as u64) {
            return Err(Error::file(
                path,
                format!("`observation.length` {length:?} disagrees with `layout` ({} values)", layout.len()),
            ));
        }
        let routes = match v.get("routes") {
            Some(r) => {
                let file: RoutesFile =
                    serde_json::from_value(r.clone()).map_err(|e| Error::file(path, format!("`routes`: {e}")))?;
                Routes::from_file(file).map_err(|e| Error::file(path, format!("`routes`: {e}")))?
            }
            None if layout.route_ahead_m.is_empty() => Routes::none(),
            None => return Err(Error::file(path, "the layout has route waypoints but the sidecar no `routes`")),
        };
        let name = |k: &str| -> Result<String, Error> {
            key("onnx")?
                .get(k)
                .and_then(|n| n.as_str())
                .map(str::to_string)
                .ok_or_else(|| Error::file(path, format!("no `onnx.{k}`")))
        };
        let algorithm = v.pointer("/training/algorithm").and_then(|a| a.as_str()).unwrap_or("unknown").to_string();
        Ok(Self { layout, routes, rules, input: name("input")?, output: name("output")?, version, algorithm })
    }

    /// Read the sidecar beside `policy` (`policy.onnx` → `policy.json`).
    pub fn of_policy(policy: &Path) -> Result<Self, Error> {
        let path = policy.with_extension("json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::file(&path, format!("cannot read: {e}")))?;
        Self::parse(&text, &path)
    }
}

/// The policy network on ONNX Runtime: batches of observations to mean actions.
pub struct Network {
    session: ort::session::Session,
    input: String,
    len: usize,
    out: Vec<f32>,
    /// Time spent in ONNX Runtime (for the benchmark).
    pub(crate) spent: std::time::Duration,
}

impl Network {
    /// Load `model` for observations of `len` values, with `threads` intra-op threads.
    pub fn load(model: &Path, sidecar: &Sidecar, threads: usize) -> Result<Self, Error> {
        if !model.is_file() {
            return Err(Error::file(model, "not found"));
        }
        let session = vibe_ort::session_from_file(model, threads.max(1)).map_err(|e| Error::Onnx(format!("{e:#}")))?;
        let input = session.inputs().first().map(|i| i.name().to_string());
        if input.as_deref() != Some(sidecar.input.as_str()) {
            return Err(Error::file(model, format!("its input is {input:?}, the sidecar says {:?}", sidecar.input)));
        }
        let (input, len) = (sidecar.input.clone(), sidecar.layout.len());
        Ok(Self { session, input, len, out: Vec::new(), spent: std::time::Duration::ZERO })
    }

    /// The actions (`(forward, left)` metres) of `n` observations laid end to end in `obs`.
    pub fn act(&mut self, obs: &[f32], n: usize) -> Result<&[f32], Error> {
        self.out.clear();
        if n == 0 {
            return Ok(&self.out);
        }
        let started = std::time::Instant::now();
        let input = ort::value::TensorRef::from_array_view(([n, self.len], obs))
            .map_err(|e| Error::Onnx(format!("input tensor: {e}")))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => input])
            .map_err(|e| Error::Onnx(format!("run: {e}")))?;
        let (shape, values) =
            outputs[0].try_extract_tensor::<f32>().map_err(|e| Error::Onnx(format!("output tensor: {e}")))?;
        if shape.len() != 2 || shape[0] != n as i64 || shape[1] != 2 {
            return Err(Error::Onnx(format!(
                "the network answered {shape:?} for {n} observations (expected [{n}, 2])"
            )));
        }
        self.out.extend_from_slice(values);
        self.spent += started.elapsed();
        Ok(&self.out)
    }
}

/// One driven agent after a [`Runtime::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentStep {
    /// Its id.
    pub id: u64,
    /// It entered in this step (its checks are all false: it had not moved yet).
    pub entered: bool,
    /// What the checks found where its last action took it (collision, off-road, goal).
    pub sensed: Sensed,
    /// The action it took now, `(forward, left)` metres.
    pub action: [f64; 2],
    /// Its state one step later: where the simulator should put it.
    pub state: State,
}

/// An exported policy driving agents in a scene (see the crate notes).
pub struct Runtime {
    pub(crate) world: OpenWorld,
    pub(crate) network: Network,
    sidecar: Sidecar,
    obs: Vec<f32>,
    actions: Vec<[f64; 2]>,
    report: Vec<AgentStep>,
}

impl Runtime {
    /// Load `policy` (its `.json` sidecar beside it) to drive agents in `scene` (GeoJSON), with one
    /// inference thread.
    pub fn load(policy: &Path, scene: &Path) -> Result<Self, Error> {
        Self::load_with_threads(policy, scene, 1)
    }

    /// As [`Self::load`], with `threads` ONNX Runtime intra-op threads.
    pub fn load_with_threads(policy: &Path, scene: &Path, threads: usize) -> Result<Self, Error> {
        if !policy.is_file() {
            return Err(Error::file(policy, "not found"));
        }
        let sidecar = Sidecar::of_policy(policy)?;
        let network = Network::load(policy, &sidecar, threads)?;
        let scene_file = vibe_shared::formats::scene::read_scene(scene)?;
        Self::new(scene_file, sidecar, network, scene)
    }

    /// A runtime over a scene already read (`name` names it in errors).
    pub fn new(
        scene: vibe_shared::formats::scene::Scene,
        sidecar: Sidecar,
        network: Network,
        name: &Path,
    ) -> Result<Self, Error> {
        let ids: Vec<u32> = {
            let mut ids: Vec<u32> = scene.exits.iter().map(|e| e.id).collect();
            ids.sort_unstable();
            ids
        };
        if ids != sidecar.layout.exit_ids {
            return Err(Error::file(
                name,
                format!(
                    "the scene's exits {ids:?} are not the policy's {:?}: this policy was trained on another scene",
                    sidecar.layout.exit_ids
                ),
            ));
        }
        let index = SceneIndex::new(scene, sidecar.layout.lidar)
            .ok_or_else(|| Error::file(name, "the scene has no finite bounds"))?
            .with_offroad_tolerance(sidecar.rules.offroad_tolerance_m);
        let world = OpenWorld::new(
            Arc::new(index),
            Arc::new(sidecar.routes.clone()),
            sidecar.layout.clone(),
            sidecar.rules.goal_radius_m,
        );
        Ok(Self { world, network, sidecar, obs: Vec::new(), actions: Vec::new(), report: Vec::new() })
    }

    /// Stop driving everyone and forget the past frames (a new episode, a new window).
    pub fn clear(&mut self) {
        self.world.clear();
    }

    /// Seconds per step.
    pub fn dt(&self) -> f64 {
        self.sidecar.layout.dt
    }

    /// The sidecar read.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// The scene, indexed.
    pub fn scene(&self) -> &SceneIndex {
        self.world.scene()
    }

    /// The goal and the distance it is reached within of a road user whose trip ends at `end`,
    /// by the rule training used (the nearest exit within `exit_match_m`, else the point).
    pub fn goal_of_end(&self, end: GroundPoint) -> (GoalSpec, f64) {
        let scene = self.world.scene();
        let cfg = vibe_sim::world::SimConfig::of_policy(&self.sidecar.layout, &self.sidecar.rules);
        let (goal, reach) = scene.goal_and_reach(end, &cfg);
        let spec = match goal {
            vibe_sim::world::Goal::Exit(k) => GoalSpec::Exit(scene.exit_id(k)),
            vibe_sim::world::Goal::Point(p) => GoalSpec::Point(p),
        };
        (spec, reach)
    }

    /// The agents driven now: (id, state).
    pub fn agents(&self) -> impl Iterator<Item = (u64, State)> + '_ {
        self.world.agents()
    }

    /// Put agent `id` at `state` before the next step (where the simulator really put it, when
    /// that is not where the action asked).
    pub fn place(&mut self, id: u64, state: State) -> Result<(), Error> {
        Ok(self.world.place(id, state)?)
    }

    /// Stop driving agent `id` from the next step on (it leaves the scene, or the simulator takes
    /// it back); its state, if it was driven.
    pub fn remove(&mut self, id: u64) -> Option<State> {
        self.world.remove(id)
    }

    /// One step: `others` are the road users the simulator moves itself, as they are now;
    /// `entering` the ones the policy drives from now on. Returns every driven agent's action and
    /// its state one step later. Nothing changes when the input is refused.
    pub fn step(&mut self, others: &[RoadUser], entering: &[AgentSpec]) -> Result<&[AgentStep], Error> {
        let sensed = self.world.frame(others, entering)?;
        let n = self.world.len();
        self.obs.resize(n * self.sidecar.layout.len(), 0.0);
        self.world.observe(&mut self.obs)?;
        let raw = self.network.act(&self.obs, n)?;
        self.actions.clear();
        self.actions.extend(raw.chunks_exact(2).map(|a| [f64::from(a[0]), f64::from(a[1])]));
        self.world.act(&self.actions)?;
        self.report.clear();
        let mut sensed = sensed.into_iter().peekable();
        for ((id, state), &action) in self.world.agents().zip(&self.actions) {
            let found = match sensed.peek() {
                Some(&(sid, s)) if sid == id => {
                    sensed.next();
                    Some(s)
                }
                _ => None,
            };
            let entered = found.is_none();
            self.report.push(AgentStep { id, entered, sensed: found.unwrap_or_default(), action, state });
        }
        Ok(&self.report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sidecar as `vibe-train export` writes it, cut down to the keys the runtime reads.
    fn sidecar_text() -> String {
        let layout = ObsLayout {
            lidar: vibe_sim::lidar::LidarConfig::default(),
            stack: 4,
            exit_ids: vec![1, 2],
            dt: 0.1,
            route_ahead_m: Vec::new(),
            motion: vibe_sim::obs::Motion::Chord,
            pace: true,
            pace_default_mps: Some(4.0),
            path: true,
            path_priority: false,
            shield: false,
        };
        let mut v = serde_json::to_value(layout.sidecar()).unwrap();
        v["layout"] = serde_json::to_value(&layout).unwrap();
        v["simulator"] = serde_json::json!({"exit_match_m": 8.0, "goal_radius_m": 3.0, "offroad_tolerance_m": 1.0});
        v["format"] = "vibe policy".into();
        v["onnx"] = serde_json::json!({"opset": 17, "input": "observation", "output": "displacement"});
        v.to_string()
    }

    #[test]
    fn a_sidecar_reads_and_bad_ones_name_what_is_wrong() {
        let p = Path::new("p.json");
        let s = Sidecar::parse(&sidecar_text(), p).unwrap();
        assert_eq!((s.layout.stack, s.version, s.input.as_str(), s.rules.goal_radius_m), (4, 4, "observation", 3.0));
        let mut v: serde_json::Value = serde_json::from_str(&sidecar_text()).unwrap();
        // layout version 5: the rule of priority in the path ahead, driven as the trainer drives it
        let mut v5 = v.clone();
        v5["layout_version"] = 5.into();
        v5["layout"]["path_priority"] = true.into();
        let s5 = Sidecar::parse(&v5.to_string(), p).unwrap();
        assert!(s5.version == 5 && s5.layout.path_priority && !s.layout.path_priority);
        let sim = vibe_sim::world::SimConfig::of_policy(&s5.layout, &s5.rules);
        assert!(sim.path_priority);
        type Edit = Box<dyn Fn(&mut serde_json::Value)>;
        let cases: Vec<(Edit, &str)> = vec![
            (Box::new(|v| drop(v.as_object_mut().unwrap().remove("layout"))), "export it again"),
            (Box::new(|v| drop(v.as_object_mut().unwrap().remove("simulator"))), "export it again"),
            (Box::new(|v| v["layout_version"] = 99.into()), "layout_version 99"),
            (Box::new(|v| v["format"] = "other".into()), "not a vibe policy sidecar"),
            (Box::new(|v| v["observation"]["length"] = 5.into()), "observation.length"),
            (
                Box::new(|v| {
                    v["layout"]["route_ahead_m"] = serde_json::json!([1.0]);
                    let n = v["observation"]["length"].as_u64().unwrap();
                    v["observation"]["length"] = (n + 2).into();
                }),
                "no `routes`",
            ),
            (Box::new(|v| drop(v["onnx"].as_object_mut().unwrap().remove("input"))), "onnx.input"),
        ];
        for (edit, want) in cases {
            let mut w = v.clone();
            edit(&mut w);
            let e = Sidecar::parse(&w.to_string(), p).unwrap_err().to_string();
            assert!(e.starts_with("p.json: ") && e.contains(want), "{e}");
        }
        v["simulator"]["goal_radius_m"] = "far".into();
        assert!(Sidecar::parse(&v.to_string(), p).unwrap_err().to_string().contains("`simulator`"));
        assert!(Sidecar::parse("{", p).unwrap_err().to_string().contains("not a JSON sidecar"));
    }

    proptest::proptest! {
        #[test]
        fn any_text_is_a_sidecar_or_an_error_naming_the_file(text in "\\PC{0,300}") {
            if let Err(e) = Sidecar::parse(&text, Path::new("x.json")) {
                proptest::prop_assert!(e.to_string().starts_with("x.json: "));
            }
        }

        #[test]
        fn cut_sidecars_never_panic(cut in 0usize..2000) {
            let t = sidecar_text();
            let cut = cut.min(t.len());
            if t.is_char_boundary(cut) {
                let _ = Sidecar::parse(&t[..cut], Path::new("x.json"));
            }
        }
    }
}
