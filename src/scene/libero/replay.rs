//! Open-loop replay and frames in the LIBERO world: actions from CSV, the trace LIBERO's
//! observations report (`robot0_eef_pos`, the two gripper qpos), and camera frames in the
//! orientation openpi's LIBERO client sends.

use std::path::Path;

use super::LiberoError;
use crate::render::{Channels, RenderProfile, Renderer};
use crate::sim::{Action, Sim};

/// Cameras: safecast's name and LIBERO's.
pub const CAMERAS: [(&str, &str); 2] = [
    ("agentview", "agentview"),
    ("eye_in_hand", "robot0_eye_in_hand"),
];

/// One row of a trace: after `step` actions, the grip site and the finger joints.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceRow {
    /// Actions taken so far.
    pub step: usize,
    /// Grip site x, world, metres.
    pub eef_x: f64,
    /// Grip site y.
    pub eef_y: f64,
    /// Grip site z.
    pub eef_z: f64,
    /// First finger joint, metres.
    pub finger_l: f64,
    /// Second finger joint, metres.
    pub finger_r: f64,
}

impl TraceRow {
    /// The row for the simulation as it is now.
    pub fn of(sim: &Sim, step: usize) -> Self {
        let p = sim.tool_pos_m();
        let f = sim.finger_qpos();
        Self {
            step,
            eef_x: p.x,
            eef_y: p.y,
            eef_z: p.z,
            finger_l: f[0],
            finger_r: f[1],
        }
    }
}

/// Reads actions: 7 comma-separated numbers per line, no header; `#` starts a comment line.
pub fn read_actions(path: &Path) -> Result<Vec<Action>, LiberoError> {
    let text = crate::files::read_to_string_capped(path, crate::files::MAX_META_BYTES)?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut out = Vec::new();
    for record in reader.records() {
        let err = |line: u64, what: String| LiberoError::State {
            path: path.to_path_buf(),
            what: format!("line {line}: {what}"),
        };
        let record =
            record.map_err(|e| err(e.position().map_or(0, |p| p.line()), e.to_string()))?;
        let line = record.position().map_or(0, |p| p.line());
        if record.len() != 7 {
            return Err(err(
                line,
                format!(
                    "{} values, expected 7 (dx, dy, dz, drx, dry, drz, gripper)",
                    record.len()
                ),
            ));
        }
        let mut a = [0.0; 7];
        for (k, field) in record.iter().enumerate() {
            a[k] = field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        line,
                        format!("value {} `{field}` is not a finite number", k + 1),
                    )
                })?;
        }
        out.push(a);
    }
    Ok(out)
}

/// Runs the actions open-loop: row 0 is the start, row i the state after action i.
pub fn replay(sim: &mut Sim, actions: &[Action]) -> Result<Vec<TraceRow>, crate::sim::SimError> {
    let mut rows = vec![TraceRow::of(sim, 0)];
    for (i, a) in actions.iter().enumerate() {
        sim.step_action(a)?;
        rows.push(TraceRow::of(sim, i + 1));
    }
    Ok(rows)
}

/// The objects' root-body positions, world, metres, by body name.
pub fn object_positions(
    sim: &Sim,
    task: &super::LiberoTask,
) -> std::collections::BTreeMap<String, [f64; 3]> {
    task.composed
        .objects
        .iter()
        .filter_map(|o| {
            let id = sim.body_id(&o.root_body).ok()?;
            let p = sim.body_pos_m(id);
            Some((o.root_body.clone(), [p.x, p.y, p.z]))
        })
        .collect()
}

/// Writes a trace as CSV with the header `step,eef_x,eef_y,eef_z,finger_l,finger_r`.
pub fn write_trace(path: &Path, rows: &[TraceRow]) -> Result<(), LiberoError> {
    let io = |e: std::io::Error| LiberoError::File(crate::files::FileError::io(path, e));
    let mut w = csv::Writer::from_path(path).map_err(|e| io(e.into()))?;
    for r in rows {
        w.serialize(r).map_err(|e| io(e.into()))?;
    }
    w.flush().map_err(io)
}

/// LIBERO's camera name for `agentview` or `eye_in_hand`.
pub fn camera_name(camera: &str) -> Option<&'static str> {
    CAMERAS
        .iter()
        .find(|(ours, _)| *ours == camera)
        .map(|(_, theirs)| *theirs)
}

/// A renderer for a LIBERO model: collision geoms (group 0) hidden, as robosuite renders.
pub fn renderer(
    sim: &Sim,
    size_px: u32,
    profile: RenderProfile,
) -> Result<Renderer, crate::render::RenderError> {
    let mut r = Renderer::new(sim.model(), size_px, profile)?;
    r.set_geom_group(0, false);
    Ok(r)
}

/// One camera's frame as openpi's LIBERO client sends it: robosuite's image (OpenGL rows,
/// bottom first) turned 180° (`img[::-1, ::-1]`), i.e. our upright frame mirrored left–right.
pub fn client_frame(
    renderer: &mut Renderer,
    sim: &mut Sim,
    camera: &str,
) -> Result<image::RgbImage, crate::render::RenderError> {
    let name = camera_name(camera).unwrap_or(camera);
    let id = Renderer::camera_id(sim.model(), name)?;
    let frame = renderer.render(sim.data_mut(), id, Channels::default())?;
    Ok(image::imageops::flip_horizontal(&frame.to_image()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_csv_errors_name_the_line() {
        let dir = std::env::temp_dir().join(format!("safecast-actions-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("ok.csv");
        std::fs::write(
            &ok,
            "# dx,dy,dz,drx,dry,drz,g\n0.1, 0,0,0,0,0,-1\n0,0,0,0,0,0,1\n",
        )
        .unwrap();
        assert_eq!(read_actions(&ok).unwrap().len(), 2);
        let bad = dir.join("bad.csv");
        std::fs::write(&bad, "0,0,0,0,0,0,1\n0,0,nan,0,0,0,1\n").unwrap();
        let e = read_actions(&bad).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("value 3"), "{e}");
        std::fs::write(&bad, "0,0,0\n").unwrap();
        assert!(
            read_actions(&bad)
                .unwrap_err()
                .to_string()
                .contains("3 values, expected 7")
        );
    }
}
