//! Foxglove's well-known `foxglove.SceneUpdate` schema, JSON-encoded, so that Foxglove's 3D
//! panel shows a recorded flight: every drone as a sphere the size of a Crazyflie with its
//! name, its risky (d_r) and cautionary (d_c) zones as translucent spheres, the obstacles the
//! same way in grey, and every agent's formation spot as a small cube. Pure: the caller gives
//! the time and the positions.

use nalgebra::Vector3;
use serde::Serialize;

/// The topic the scene is recorded on.
pub const SCENE_TOPIC: &str = "/scene";

/// The schema name Foxglove recognises.
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// The part of Foxglove's SceneUpdate JSON schema that these messages use.
pub const SCENE_UPDATE_SCHEMA: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "foxglove.SceneUpdate",
  "description": "An update to the entities displayed in a 3D scene",
  "type": "object",
  "$defs": {
    "time": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
    "vector3": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
    "quaternion": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}},
    "pose": {"type": "object", "properties": {"position": {"$ref": "#/$defs/vector3"}, "orientation": {"$ref": "#/$defs/quaternion"}}},
    "color": {"type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}},
    "shape": {"type": "object", "properties": {"pose": {"$ref": "#/$defs/pose"}, "size": {"$ref": "#/$defs/vector3"}, "color": {"$ref": "#/$defs/color"}}},
    "text": {"type": "object", "properties": {"pose": {"$ref": "#/$defs/pose"}, "billboard": {"type": "boolean"}, "font_size": {"type": "number"}, "scale_invariant": {"type": "boolean"}, "color": {"$ref": "#/$defs/color"}, "text": {"type": "string"}}}
  },
  "properties": {
    "deletions": {"type": "array", "items": {"type": "object", "properties": {"timestamp": {"$ref": "#/$defs/time"}, "type": {"type": "integer"}, "id": {"type": "string"}}}},
    "entities": {"type": "array", "items": {"type": "object", "properties": {
      "timestamp": {"$ref": "#/$defs/time"},
      "frame_id": {"type": "string"},
      "id": {"type": "string"},
      "lifetime": {"$ref": "#/$defs/time"},
      "frame_locked": {"type": "boolean"},
      "metadata": {"type": "array", "items": {"type": "object", "properties": {"key": {"type": "string"}, "value": {"type": "string"}}}},
      "arrows": {"type": "array"},
      "cubes": {"type": "array", "items": {"$ref": "#/$defs/shape"}},
      "spheres": {"type": "array", "items": {"$ref": "#/$defs/shape"}},
      "cylinders": {"type": "array"},
      "lines": {"type": "array"},
      "triangles": {"type": "array"},
      "texts": {"type": "array", "items": {"$ref": "#/$defs/text"}},
      "models": {"type": "array"}
    }}}
  }
}"##;

/// The frame every entity is in: the positioning system's world frame.
pub const FRAME: &str = "world";

/// Diameter drawn for a Crazyflie 2.1 (92 mm motor to motor), m.
const BODY: f64 = 0.092;

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
struct Time {
    sec: u64,
    nsec: u32,
}

impl Time {
    fn from_nanos(ns: u64) -> Self {
        Time {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
struct Pose {
    position: Xyz,
    orientation: Quat,
}

/// An RGBA colour, each 0..1.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Rgba {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
struct Shape {
    pose: Pose,
    size: Xyz,
    color: Rgba,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
struct TextPrimitive {
    pose: Pose,
    billboard: bool,
    font_size: f64,
    scale_invariant: bool,
    color: Rgba,
    text: String,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
struct KeyValue {
    key: String,
    value: String,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
struct Entity {
    timestamp: Time,
    frame_id: &'static str,
    id: String,
    lifetime: Time,
    frame_locked: bool,
    metadata: Vec<KeyValue>,
    arrows: Vec<()>,
    cubes: Vec<Shape>,
    spheres: Vec<Shape>,
    cylinders: Vec<()>,
    lines: Vec<()>,
    triangles: Vec<()>,
    texts: Vec<TextPrimitive>,
    models: Vec<()>,
}

/// One `foxglove.SceneUpdate` message.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SceneUpdate {
    deletions: Vec<()>,
    entities: Vec<Entity>,
}

/// One object of the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneObject<'a> {
    /// Its name (the entity id).
    pub name: &'a str,
    /// Where it is.
    pub p: Vector3<f64>,
    /// Its zones: (d_r, d_c), m.
    pub zones: (f64, f64),
    /// Its formation spot, for an agent.
    pub spot: Option<Vector3<f64>>,
    /// What it is doing ("flying", "landing", "lost", "obstacle").
    pub status: &'a str,
}

fn pose(p: &Vector3<f64>) -> Pose {
    Pose {
        position: Xyz {
            x: p.x,
            y: p.y,
            z: p.z,
        },
        orientation: Quat {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    }
}

fn ball(p: &Vector3<f64>, diameter: f64, color: Rgba) -> Shape {
    Shape {
        pose: pose(p),
        size: Xyz {
            x: diameter,
            y: diameter,
            z: diameter,
        },
        color,
    }
}

/// Agent `i`'s colour, as in the report's figures.
fn agent_color(i: usize) -> Rgba {
    let (r, g, b) = crate::colours::AGENTS[i % crate::colours::AGENTS.len()];
    Rgba {
        r: r as f64 / 255.0,
        g: g as f64 / 255.0,
        b: b as f64 / 255.0,
        a: 1.0,
    }
}

/// The scene at `log_time_ns` (the recording's clock): agents then obstacles.
pub fn scene(
    log_time_ns: u64,
    agents: &[SceneObject<'_>],
    obstacles: &[SceneObject<'_>],
) -> SceneUpdate {
    let timestamp = Time::from_nanos(log_time_ns);
    let grey = Rgba {
        r: 0.25,
        g: 0.25,
        b: 0.25,
        a: 1.0,
    };
    let mut entities = Vec::with_capacity(agents.len() + obstacles.len());
    let objects = agents
        .iter()
        .enumerate()
        .map(|(i, o)| (o, agent_color(i)))
        .chain(obstacles.iter().map(|o| (o, grey)));
    for (o, color) in objects {
        let risky = Rgba {
            r: 0.84,
            g: 0.15,
            b: 0.16,
            a: 0.18,
        };
        let cautionary = Rgba { a: 0.07, ..color };
        let mut spheres = vec![
            ball(&o.p, BODY, color),
            ball(&o.p, 2.0 * o.zones.0, risky),
            ball(&o.p, 2.0 * o.zones.1, cautionary),
        ];
        if o.status == "lost" {
            spheres.truncate(1);
        }
        let cubes = o
            .spot
            .iter()
            .map(|s| Shape {
                size: Xyz {
                    x: 0.04,
                    y: 0.04,
                    z: 0.04,
                },
                ..ball(s, 0.04, Rgba { a: 0.8, ..color })
            })
            .collect();
        entities.push(Entity {
            timestamp,
            frame_id: FRAME,
            id: o.name.to_string(),
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: vec![KeyValue {
                key: "status".into(),
                value: o.status.to_string(),
            }],
            arrows: Vec::new(),
            cubes,
            spheres,
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: vec![TextPrimitive {
                pose: pose(&(o.p + Vector3::new(0.0, 0.0, 0.12))),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Rgba {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 1.0,
                },
                text: o.name.to_string(),
            }],
            models: Vec::new(),
        });
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drone_is_a_body_sphere_two_zone_spheres_a_spot_and_a_label() {
        let agents = [SceneObject {
            name: "cf1",
            p: Vector3::new(1.0, 2.0, 1.0),
            zones: (0.4, 0.7),
            spot: Some(Vector3::new(1.0, 2.5, 1.0)),
            status: "flying",
        }];
        let obstacles = [SceneObject {
            name: "ob",
            p: Vector3::new(0.0, 0.0, 1.0),
            zones: (0.4, 0.7),
            spot: None,
            status: "obstacle",
        }];
        let v = serde_json::to_value(scene(1_500_000_000, &agents, &obstacles)).unwrap();
        let e = &v["entities"][0];
        assert_eq!(e["id"], "cf1");
        assert_eq!(e["frame_id"], "world");
        assert_eq!(
            e["timestamp"],
            serde_json::json!({"sec": 1, "nsec": 500_000_000})
        );
        let spheres = e["spheres"].as_array().unwrap();
        assert_eq!(spheres.len(), 3);
        assert_eq!(spheres[1]["size"]["x"], 0.8, "d_r sphere: diameter 2 d_r");
        assert_eq!(spheres[2]["size"]["x"], 1.4);
        assert_eq!(
            spheres[0]["pose"]["position"],
            serde_json::json!({"x": 1.0, "y": 2.0, "z": 1.0})
        );
        assert_eq!(e["cubes"][0]["pose"]["position"]["y"], 2.5);
        assert_eq!(e["texts"][0]["text"], "cf1");
        for k in ["arrows", "cylinders", "lines", "triangles", "models"] {
            assert_eq!(e[k], serde_json::json!([]), "{k}");
        }
        assert_eq!(v["entities"][1]["id"], "ob");
        assert!(v["entities"][1]["cubes"].as_array().unwrap().is_empty());
        assert_eq!(v["deletions"], serde_json::json!([]));
        // The schema is JSON.
        let s: serde_json::Value = serde_json::from_str(SCENE_UPDATE_SCHEMA).unwrap();
        assert_eq!(s["title"], SCENE_UPDATE);
    }
}
