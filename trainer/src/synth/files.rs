//! Writes the built-in scene's files: the map (GeoJSON), the true camera (TOML), the landmarks
//! with their true positions (CSV) and the expert's traffic (trajectory CSV at 15 Hz).

use super::builtin;
use super::expert::{simulate, ExpertConfig};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use vibe_shared::formats::camera::write_camera;
use vibe_shared::formats::landmarks::write_landmarks;
use vibe_shared::formats::scene::write_scene;
use vibe_shared::formats::trajectory::{write_trajectories, TrajectoryTable};
use vibe_shared::TrajectoryPoint;

/// File name of the scene map in the output folder.
pub const SCENE_FILE: &str = "scene.geojson";
/// File name of the true camera.
pub const CAMERA_FILE: &str = "camera.toml";
/// File name of the landmarks.
pub const LANDMARKS_FILE: &str = "landmarks.csv";
/// File name of the expert traffic.
pub const TRAJECTORIES_FILE: &str = "trajectories.csv";

/// What [`write_builtin`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The paths written, in the order above.
    pub paths: Vec<PathBuf>,
    /// Number of landmarks.
    pub landmarks: usize,
    /// The traffic's rows (also in the trajectory file).
    pub points: Vec<TrajectoryPoint>,
}

/// Writes the built-in scene's four files into `dir` (created if missing), with the traffic of
/// `traffic`.
pub fn write_builtin(dir: &Path, traffic: ExpertConfig) -> Result<Written> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let points = simulate(traffic)?;
    if points.is_empty() {
        anyhow::bail!("no traffic in {} s (a trajectory file needs rows): ask for more minutes", traffic.duration_s);
    }
    let scene_path = dir.join(SCENE_FILE);
    write_scene(&scene_path, &builtin::scene())?;
    let camera = builtin::camera();
    let camera_path = dir.join(CAMERA_FILE);
    write_camera(&camera_path, &camera.to_file())?;
    let landmarks = builtin::landmarks(&camera);
    let landmarks_path = dir.join(LANDMARKS_FILE);
    write_landmarks(&landmarks_path, &landmarks)?;
    let traj_path = dir.join(TRAJECTORIES_FILE);
    write_trajectories(&traj_path, &TrajectoryTable::from_points(points.clone()))?;
    Ok(Written { paths: vec![scene_path, camera_path, landmarks_path, traj_path], landmarks: landmarks.len(), points })
}

/// The time gaps (s) between cars on each arm's entry lane 40 m out, and on the circulating
/// lane halfway between the arms.
pub fn builtin_time_gaps(points: &[TrajectoryPoint]) -> (Vec<f64>, Vec<f64>) {
    use super::realism::time_gaps;
    use vibe_shared::GroundPoint;
    let mut entry_gaps = Vec::new();
    let mut ring_gaps = Vec::new();
    for k in 0..builtin::ARMS {
        let (a, b) = (builtin::arm_point(k, 40.0, 0.0), builtin::arm_point(k, 40.0, builtin::LANE_WIDTH));
        entry_gaps.extend(time_gaps(points, a, b));
        // a radial line across the circulating lane, halfway between two arms
        let ang = builtin::arm_angle(k) + std::f64::consts::FRAC_PI_4;
        let at = |r: f64| GroundPoint::new(r * ang.cos(), r * ang.sin());
        ring_gaps.extend(time_gaps(points, at(builtin::ISLAND_RADIUS), at(builtin::RING_OUTER)));
    }
    (entry_gaps, ring_gaps)
}

/// The realism sanity table of built-in traffic: car and pedestrian speeds, car accelerations
/// and the time gaps of [`builtin_time_gaps`].
pub fn realism_table(points: &[TrajectoryPoint]) -> String {
    use super::realism::{accelerations, speeds, summarise, table};
    use vibe_shared::RoadUserClass;
    let (entry_gaps, ring_gaps) = builtin_time_gaps(points);
    let moving: Vec<f64> = speeds(points, RoadUserClass::Car).into_iter().filter(|&v| v > 0.5).collect();
    table(&[
        ("car speed (m/s)", summarise(&speeds(points, RoadUserClass::Car))),
        ("car speed when moving > 0.5 m/s", summarise(&moving)),
        ("car acceleration (m/s²)", summarise(&accelerations(points, RoadUserClass::Car))),
        ("pedestrian speed (m/s)", summarise(&speeds(points, RoadUserClass::Pedestrian))),
        ("time gap, entry lanes 40 m out (s)", summarise(&entry_gaps)),
        ("time gap, circulating lane (s)", summarise(&ring_gaps)),
    ])
}

/// Draws the realism PNG of built-in traffic: car speeds, entry and circulating time gaps.
pub fn realism_png(path: &Path, points: &[TrajectoryPoint]) -> Result<()> {
    use super::realism::{draw_histograms, speeds, Panel};
    let (entry, ring) = builtin_time_gaps(points);
    let car = speeds(points, vibe_shared::RoadUserClass::Car);
    draw_histograms(
        path,
        &[
            Panel { title: "car speed (m/s)", values: &car, lo: 0.0, hi: 16.0, bins: 32 },
            Panel { title: "time gap, entry lanes (s)", values: &entry, lo: 0.0, hi: 60.0, bins: 30 },
            Panel { title: "time gap, circulating lane (s)", values: &ring, lo: 0.0, hi: 30.0, bins: 30 },
        ],
    )
}
