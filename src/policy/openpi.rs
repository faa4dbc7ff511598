//! openpi message layouts (SPEC §6): observations with LIBERO keys, and action replies
//! `{"actions": [H, 7], "policy_timing": {...}, <hidden_key>: [D] | [K, D]}`. Shared by the
//! websocket client and server.

use rmpv::Value;

use super::msgpack_numpy::{self as mn, NdArray, decode_array, encode_array, map_get};
use super::{
    Hidden, Image, Inference, Observation, actions_from_array, check_action_shape,
    check_hidden_shape, hidden_from_array,
};

/// Request key of the agentview image (`uint8 [H, W, 3]`).
pub const KEY_IMAGE: &str = "observation/image";
/// Request key of the wrist image (`uint8 [H, W, 3]`).
pub const KEY_WRIST: &str = "observation/wrist_image";
/// Request key of the 8-D state.
pub const KEY_STATE: &str = "observation/state";
/// Request key of the instruction.
pub const KEY_PROMPT: &str = "prompt";
/// Reply key of the action chunk (`[H, 7]`).
pub const KEY_ACTIONS: &str = "actions";
/// Reply key of the policy's own timing map (`infer_ms`).
pub const KEY_POLICY_TIMING: &str = "policy_timing";
/// Reply key of the server's timing map.
pub const KEY_SERVER_TIMING: &str = "server_timing";

fn image_array(img: &Image) -> NdArray {
    NdArray::from_u8(
        vec![img.height as usize, img.width as usize, 3],
        img.rgb.clone(),
    )
}

/// The msgpack map of an observation (str keys, arrays as msgpack-numpy).
pub fn obs_to_value(obs: &Observation) -> Value {
    let mut map = Vec::with_capacity(4);
    if let Some(img) = &obs.agentview {
        map.push((Value::from(KEY_IMAGE), encode_array(&image_array(img))));
    }
    if let Some(img) = &obs.wrist {
        map.push((Value::from(KEY_WRIST), encode_array(&image_array(img))));
    }
    map.push((
        Value::from(KEY_STATE),
        encode_array(&NdArray::from_f32(vec![8], &obs.state)),
    ));
    map.push((Value::from(KEY_PROMPT), Value::from(obs.prompt.as_str())));
    Value::Map(map)
}

fn image_from_value(v: &Value, key: &str) -> Result<Image, String> {
    let arr = decode_array(v)
        .map_err(|e| format!("{key}: {e}"))?
        .ok_or_else(|| format!("{key} is not an ndarray"))?;
    match (arr.dtype, arr.shape.as_slice()) {
        (mn::Dtype::U8, [h, w, 3]) => Ok(Image {
            width: *w as u32,
            height: *h as u32,
            rgb: arr.data,
        }),
        (d, s) => Err(format!("{key} must be uint8 [H, W, 3], got {d:?} {s:?}")),
    }
}

/// Parses an observation map (the server side).
pub fn value_to_obs(v: &Value) -> Result<Observation, String> {
    let map = v.as_map().ok_or("observation is not a map")?;
    let agentview = map_get(map, KEY_IMAGE)
        .map(|v| image_from_value(v, KEY_IMAGE))
        .transpose()?;
    let wrist = map_get(map, KEY_WRIST)
        .map(|v| image_from_value(v, KEY_WRIST))
        .transpose()?;
    let state_v = map_get(map, KEY_STATE).ok_or(format!("missing {KEY_STATE}"))?;
    let state_a = decode_array(state_v)
        .map_err(|e| format!("{KEY_STATE}: {e}"))?
        .ok_or(format!("{KEY_STATE} is not an ndarray"))?;
    let values = state_a.to_f32();
    let state: [f32; 8] = values
        .as_slice()
        .try_into()
        .map_err(|_| format!("{KEY_STATE} has {} values, expected 8", values.len()))?;
    let prompt = match map_get(map, KEY_PROMPT) {
        Some(Value::String(s)) => s.as_str().unwrap_or_default().to_string(),
        Some(Value::Binary(b)) => String::from_utf8_lossy(b).into_owned(),
        Some(other) => return Err(format!("{KEY_PROMPT} is {other}, not a string")),
        None => String::new(),
    };
    Ok(Observation {
        agentview,
        wrist,
        state,
        prompt,
    })
}

/// The reply map for an inference (the server side).
pub fn inference_to_value(inf: &Inference, hidden_key: &str, server_infer_ms: f64) -> Value {
    let flat: Vec<f32> = inf.actions.iter().flatten().copied().collect();
    let mut map = vec![
        (
            Value::from(KEY_ACTIONS),
            encode_array(&NdArray::from_f32(vec![inf.actions.len(), 7], &flat)),
        ),
        (
            Value::from(KEY_POLICY_TIMING),
            Value::Map(vec![(Value::from("infer_ms"), Value::F64(server_infer_ms))]),
        ),
    ];
    if let Some(h) = &inf.hidden {
        map.push((
            Value::from(hidden_key),
            encode_array(&NdArray::from_f32(h.shape.clone(), &h.data)),
        ));
    }
    Value::Map(map)
}

/// What a reply map holds: actions, optional hidden state, optional server time.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// The action chunk, rows of Δpos (3), Δaxis-angle (3), gripper.
    pub actions: Vec<[f32; 7]>,
    /// The hidden state, if the reply has one.
    pub hidden: Option<Hidden>,
    /// The server-side inference time, ms, if sent.
    pub server_ms: Option<f64>,
}

/// Errors of [`value_to_reply`]: malformed layout versus bad actions.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplyError {
    /// The reply's layout is wrong; holds what.
    Malformed(String),
    /// The actions are bad (shape or non-finite values).
    Actions(super::PolicyError),
}

fn timing_ms(map: &[(Value, Value)], key: &str) -> Option<f64> {
    let t = map_get(map, key)?.as_map()?;
    mn::unwrap_generic(map_get(t, "infer_ms")?).as_f64()
}

/// Parses a reply map (the client side).
pub fn value_to_reply(v: &Value, hidden_key: &str) -> Result<Reply, ReplyError> {
    let map = v
        .as_map()
        .ok_or_else(|| ReplyError::Malformed(format!("reply is {}, not a map", kind(v))))?;
    let av = map_get(map, KEY_ACTIONS)
        .ok_or_else(|| ReplyError::Malformed(format!("reply has no `{KEY_ACTIONS}` key")))?;
    let arr = decode_array(av)
        .map_err(|e| ReplyError::Malformed(format!("{KEY_ACTIONS}: {e}")))?
        .ok_or_else(|| ReplyError::Malformed(format!("`{KEY_ACTIONS}` is not an ndarray")))?;
    // Shapes are checked against their bounds before any value is converted.
    check_action_shape(&arr.shape).map_err(ReplyError::Actions)?;
    let actions = actions_from_array(&arr.shape, &arr.to_f32()).map_err(ReplyError::Actions)?;
    let bad_hidden = |detail: String| {
        ReplyError::Actions(super::PolicyError::BadHidden {
            detail: format!("`{hidden_key}`: {detail}"),
        })
    };
    let hidden = match map_get(map, hidden_key) {
        None | Some(Value::Nil) => None,
        Some(hv) => {
            let h = decode_array(hv)
                .map_err(|e| ReplyError::Malformed(format!("{hidden_key}: {e}")))?
                .ok_or_else(|| {
                    ReplyError::Malformed(format!("`{hidden_key}` is not an ndarray"))
                })?;
            check_hidden_shape(&h.shape).map_err(bad_hidden)?;
            Some(hidden_from_array(&h.shape, h.to_f32()).map_err(bad_hidden)?)
        }
    };
    let server_ms = timing_ms(map, KEY_POLICY_TIMING).or_else(|| timing_ms(map, KEY_SERVER_TIMING));
    Ok(Reply {
        actions,
        hidden,
        server_ms,
    })
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Nil => "nil",
        Value::Boolean(_) => "a bool",
        Value::Integer(_) => "an integer",
        Value::F32(_) | Value::F64(_) => "a float",
        Value::String(_) => "a string",
        Value::Binary(_) => "bytes",
        Value::Array(_) => "a list",
        Value::Map(_) => "a map",
        Value::Ext(..) => "an extension value",
    }
}

/// Converts JSON into msgpack (metadata frames).
pub fn json_to_value(j: &serde_json::Value) -> Value {
    match j {
        serde_json::Value::Null => Value::Nil,
        serde_json::Value::Bool(b) => Value::Boolean(*b),
        serde_json::Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                Value::from(u)
            } else if let Some(i) = n.as_i64() {
                Value::from(i)
            } else {
                Value::F64(n.as_f64().unwrap_or(f64::NAN))
            }
        }
        serde_json::Value::String(s) => Value::from(s.as_str()),
        serde_json::Value::Array(a) => Value::Array(a.iter().map(json_to_value).collect()),
        serde_json::Value::Object(o) => Value::Map(
            o.iter()
                .map(|(k, v)| (Value::from(k.as_str()), json_to_value(v)))
                .collect(),
        ),
    }
}

/// Converts msgpack into JSON (metadata frames); arrays become `{"dtype", "shape"}`, bytes a
/// length note.
pub fn value_to_json(v: &Value) -> serde_json::Value {
    use serde_json::json;
    if let Ok(Some(a)) = decode_array(v) {
        return json!({"ndarray": {"dtype": a.dtype.as_numpy(), "shape": a.shape}});
    }
    match mn::unwrap_generic(v) {
        Value::Nil => serde_json::Value::Null,
        Value::Boolean(b) => json!(b),
        Value::Integer(i) => i
            .as_i64()
            .map(|x| json!(x))
            .or_else(|| i.as_u64().map(|x| json!(x)))
            .unwrap_or(serde_json::Value::Null),
        Value::F32(f) => json!(f),
        Value::F64(f) => json!(f),
        Value::String(s) => json!(s.as_str().unwrap_or_default()),
        Value::Binary(b) => json!(format!("<{} bytes>", b.len())),
        Value::Array(a) => serde_json::Value::Array(a.iter().map(value_to_json).collect()),
        Value::Map(m) => {
            let mut o = serde_json::Map::new();
            for (k, val) in m {
                let key = match k {
                    Value::String(s) => s.as_str().unwrap_or_default().to_string(),
                    Value::Binary(b) => String::from_utf8_lossy(b).into_owned(),
                    other => other.to_string(),
                };
                o.insert(key, value_to_json(val));
            }
            serde_json::Value::Object(o)
        }
        Value::Ext(t, d) => json!(format!("<ext {t}: {} bytes>", d.len())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Timing;

    #[test]
    fn obs_round_trip() {
        let obs = Observation {
            agentview: Some(Image {
                width: 2,
                height: 1,
                rgb: vec![1, 2, 3, 4, 5, 6],
            }),
            wrist: None,
            state: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.02, -0.02],
            prompt: "pick up the black bowl".into(),
        };
        let bytes = mn::pack(&obs_to_value(&obs));
        let back = value_to_obs(&mn::unpack(&bytes).unwrap()).unwrap();
        assert_eq!(back, obs);
    }

    #[test]
    fn reply_round_trip() {
        let inf = Inference {
            actions: vec![[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, -1.0]; 3],
            hidden: Some(Hidden {
                shape: vec![2, 4],
                data: (0..8).map(|i| i as f32).collect(),
            }),
            timing: Timing::default(),
        };
        let v = inference_to_value(&inf, "hs", 12.5);
        let r = value_to_reply(&mn::unpack(&mn::pack(&v)).unwrap(), "hs").unwrap();
        assert_eq!(r.actions, inf.actions);
        assert_eq!(r.hidden, inf.hidden);
        assert_eq!(r.server_ms, Some(12.5));
        // A different hidden key finds nothing.
        let r2 = value_to_reply(&v, "hidden_state").unwrap();
        assert_eq!(r2.hidden, None);
    }

    #[test]
    fn json_value_round_trip() {
        let j = serde_json::json!({"a": [1, -2, 2.5], "b": {"c": "d"}, "e": null, "f": true});
        assert_eq!(value_to_json(&json_to_value(&j)), j);
    }
}
