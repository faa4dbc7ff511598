//! JSON schemas of the JSON channels (stored in the MCAP schema records).

/// `/rollout/step`.
pub const STEP: &str = r#"{
  "title": "safecast.Step",
  "type": "object",
  "properties": {
    "step": {"type": "integer", "description": "control step, 0-based"},
    "ee_pos_m": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3, "description": "end-effector position, world frame, metres"},
    "proprio": {"type": "array", "items": {"type": "number"}, "minItems": 8, "maxItems": 8, "description": "eef pos (3), eef axis-angle (3), 2 finger qpos"},
    "action": {"type": "array", "items": {"type": "number"}, "minItems": 7, "maxItems": 7, "description": "dpos (3), daxis-angle (3), gripper"}
  },
  "required": ["step", "ee_pos_m", "proprio", "action"]
}"#;

/// `/rollout/meta`.
pub const META: &str = r#"{
  "title": "safecast.RolloutMeta",
  "type": "object",
  "properties": {
    "id": {"type": "string"},
    "task": {"type": "string"},
    "init": {"type": "integer"},
    "seed": {"type": "integer"},
    "prompt": {"type": "string"},
    "perturbation_ids": {"type": "array", "items": {"type": "string"}},
    "split": {"type": "string"},
    "policy_address": {"type": "string"},
    "policy_metadata": {},
    "label": {"type": "string", "enum": ["success", "failure", "aborted", "stopped"]},
    "termination": {"type": "string"},
    "steps": {"type": "integer"},
    "timings": {
      "type": "object",
      "properties": {
        "wall_secs": {"type": "number"},
        "inferences": {"type": "integer"},
        "infer_ms_total": {"type": "number"},
        "infer_ms_max": {"type": "number"},
        "server_ms_total": {"type": ["number", "null"]}
      }
    },
    "monitor": {
      "type": "object",
      "description": "runtime monitor (--monitor): detector, alarm_inference, alarm_control_step, goal_at_alarm, unstopped_label, ..."
    }
  },
  "required": ["id", "task", "init", "seed", "prompt", "split", "policy_address", "label", "termination", "steps"]
}"#;

/// `foxglove.CompressedImage`, JSON encoding (bytes as base64).
pub const COMPRESSED_IMAGE: &str = r#"{
  "title": "foxglove.CompressedImage",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
    "frame_id": {"type": "string"},
    "data": {"type": "string", "contentEncoding": "base64"},
    "format": {"type": "string"}
  }
}"#;

/// `foxglove.RawImage`, JSON encoding (bytes as base64).
pub const RAW_IMAGE: &str = r#"{
  "title": "foxglove.RawImage",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
    "frame_id": {"type": "string"},
    "width": {"type": "integer", "minimum": 0},
    "height": {"type": "integer", "minimum": 0},
    "encoding": {"type": "string"},
    "step": {"type": "integer", "minimum": 0},
    "data": {"type": "string", "contentEncoding": "base64"}
  }
}"#;
