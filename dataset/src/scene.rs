//! The typed scene records: what the simulator knows of a world at one phase (or one robot
//! step), as written to the `/scene` channel of an episode log and read back by viz and the
//! benchmarks.
//!
//! One record per phase, self-contained: a counting scene lists every object with its shape,
//! size, colour, pose and whether it is in area C or in the storage tray, the area and the
//! tray, and the robot's pose; a pouring scene holds the cup, the particles' radius and colour
//! and every particle's position. Units: metres and radians; world z up; quaternions `(x, y, z,
//! w)`. The JSON form is internally tagged by `task`, and [`scene_json_schema`] is its JSON
//! Schema (the MCAP channel's schema, snapshot-tested: a change is a format change).
//!
//! The simulator's randomization record lists the same [`ObjectInfo`] (counting) and [`Cup`]
//! (pouring) once per episode.

use serde::{Deserialize, Serialize};

use crate::info::Task;

/// Schema name of the scene channel.
pub const SCENE_SCHEMA_NAME: &str = "phasebench.SceneState";

/// The shape of an object at its real size (metres), in the object's own frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// A box with these half extents.
    Box {
        /// Half extents along x, y, z.
        half: [f32; 3],
    },
    /// A cylinder along its z axis.
    Cylinder {
        /// Radius.
        radius: f32,
        /// Half height.
        half_height: f32,
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f32,
    },
    /// A capsule along its z axis.
    Capsule {
        /// Radius.
        radius: f32,
        /// Half height of the cylindrical part.
        half_height: f32,
    },
    /// The convex hull of these points.
    Convex {
        /// Hull points.
        points: Vec<[f32; 3]>,
    },
}

/// What an object is: its id, shape and colour (the same at every phase).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ObjectInfo {
    /// Index of the object in its episode.
    pub id: u32,
    /// Shape and size.
    pub shape: Shape,
    /// Linear RGBA colour in `[0, 1]`.
    pub color: [f32; 4],
}

/// One object at one phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SceneObject {
    /// Index of the object in its episode.
    pub id: u32,
    /// Shape and size.
    pub shape: Shape,
    /// Linear RGBA colour in `[0, 1]`.
    pub color: [f32; 4],
    /// Position of the object's origin in the world.
    pub position: [f32; 3],
    /// Orientation quaternion `(x, y, z, w)`.
    pub rotation: [f32; 4],
    /// Whether its centre is inside area C (what the ground-truth count counts).
    pub in_area: bool,
    /// Whether its centre is inside the storage tray.
    pub in_storage: bool,
}

impl SceneObject {
    /// The object's description without its pose.
    pub fn info(&self) -> ObjectInfo {
        ObjectInfo {
            id: self.id,
            shape: self.shape.clone(),
            color: self.color,
        }
    }
}

/// An axis-aligned rectangle on the floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Rect {
    /// Centre (x, y).
    pub center: [f32; 2],
    /// Half extents (x, y).
    pub half_size: [f32; 2],
}

impl Rect {
    /// Whether the floor point `(x, y)` is inside (edges included).
    pub fn contains(&self, x: f32, y: f32) -> bool {
        (x - self.center[0]).abs() <= self.half_size[0]
            && (y - self.center[1]).abs() <= self.half_size[1]
    }
}

/// The mobile robot's base on the floor; its head camera (the robot view) sits above
/// `position`, looking along `heading`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RobotPose {
    /// Base position (x, y).
    pub position: [f32; 2],
    /// Heading about world z, radians (0 faces +x).
    pub heading: f32,
}

/// The counting world at one phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CountingScene {
    /// Phase index (or robot step).
    pub phase: u16,
    /// Ground truth: objects whose centre is in area C.
    pub objects_in_area: u32,
    /// Area C (not drawn in the images).
    pub area: Rect,
    /// The storage tray.
    pub storage: Rect,
    /// Every object, by id.
    pub objects: Vec<SceneObject>,
    /// The robot, where the scene has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotPose>,
}

/// The randomized cup of the pouring task: an elliptical cylinder standing at the origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Cup {
    /// Rim semi-axis along the cup's x, metres.
    pub rx: f32,
    /// Rim semi-axis along the cup's y, metres.
    pub ry: f32,
    /// Height, metres.
    pub height: f32,
    /// Rotation about the vertical axis, radians.
    pub yaw: f32,
    /// RGBA colour (alpha < 1: transparent).
    pub color: [f32; 4],
}

/// The pouring world at one phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PouringScene {
    /// Phase index (or robot step).
    pub phase: u16,
    /// Ground truth: particles inside the cup.
    pub particles_in_cup: u32,
    /// The cup.
    pub cup: Cup,
    /// Particle radius, metres.
    pub particle_radius: f32,
    /// Particle RGBA colour.
    pub particle_color: [f32; 4],
    /// Every particle's centre (inside the cup or not).
    pub particles: Vec<[f32; 3]>,
}

/// The scene state of one phase, for either task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "task", rename_all = "snake_case")]
pub enum SceneState {
    /// Counting (floor cleaning and spreading).
    Counting(CountingScene),
    /// Pouring.
    Pouring(PouringScene),
}

impl SceneState {
    /// The task the scene belongs to.
    pub fn task(&self) -> Task {
        match self {
            Self::Counting(_) => Task::Counting,
            Self::Pouring(_) => Task::Pouring,
        }
    }

    /// The phase (or step) it shows.
    pub fn phase(&self) -> u16 {
        match self {
            Self::Counting(s) => s.phase,
            Self::Pouring(s) => s.phase,
        }
    }

    /// The counting scene, if it is one.
    pub fn as_counting(&self) -> Option<&CountingScene> {
        match self {
            Self::Counting(s) => Some(s),
            Self::Pouring(_) => None,
        }
    }

    /// The pouring scene, if it is one.
    pub fn as_pouring(&self) -> Option<&PouringScene> {
        match self {
            Self::Pouring(s) => Some(s),
            Self::Counting(_) => None,
        }
    }

    /// The ground-truth count it records: objects in area C, or particles in the cup.
    pub fn count(&self) -> u32 {
        match self {
            Self::Counting(s) => s.objects_in_area,
            Self::Pouring(s) => s.particles_in_cup,
        }
    }
}

/// The JSON Schema (draft 2020-12) of [`SceneState`], as the MCAP scene channel carries it.
pub fn scene_json_schema() -> serde_json::Value {
    serde_json::to_value(schemars::schema_for!(SceneState)).expect("a schema is JSON")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counting() -> SceneState {
        SceneState::Counting(CountingScene {
            phase: 3,
            objects_in_area: 1,
            area: Rect {
                center: [0.0, 0.0],
                half_size: [1.0, 1.0],
            },
            storage: Rect {
                center: [1.75, 0.0],
                half_size: [0.4, 0.6],
            },
            objects: vec![
                SceneObject {
                    id: 0,
                    shape: Shape::Box {
                        half: [0.1, 0.05, 0.04],
                    },
                    color: [0.2, 0.4, 0.6, 1.0],
                    position: [0.5, -0.25, 0.04],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                    in_area: true,
                    in_storage: false,
                },
                SceneObject {
                    id: 1,
                    shape: Shape::Convex {
                        points: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.05]],
                    },
                    color: [1.0, 0.0, 0.0, 0.5],
                    position: [1.7, 0.1, 0.02],
                    rotation: [0.0, 0.0, 0.707_106_77, 0.707_106_77],
                    in_area: false,
                    in_storage: true,
                },
            ],
            robot: Some(RobotPose {
                position: [1.0, 0.3],
                heading: 3.0,
            }),
        })
    }

    #[test]
    fn scenes_round_trip_through_json_with_a_task_tag() {
        let pouring = SceneState::Pouring(PouringScene {
            phase: 2,
            particles_in_cup: 46,
            cup: Cup {
                rx: 0.05,
                ry: 0.04,
                height: 0.1,
                yaw: 1.0,
                color: [0.1, 0.2, 0.3, 0.4],
            },
            particle_radius: 0.0045,
            particle_color: [1.0, 1.0, 0.0, 1.0],
            particles: vec![[0.0, 0.0, 0.01]; 3],
        });
        for scene in [counting(), pouring] {
            let json = serde_json::to_value(&scene).unwrap();
            assert_eq!(json["task"], scene.task().as_str());
            let back: SceneState = serde_json::from_value(json).unwrap();
            assert_eq!(back, scene);
        }
    }

    #[test]
    fn malformed_scenes_do_not_parse() {
        let mut json = serde_json::to_value(counting()).unwrap();
        json["objects"][0]["shape"]["kind"] = "torus".into();
        assert!(serde_json::from_value::<SceneState>(json).is_err());
        let mut json = serde_json::to_value(counting()).unwrap();
        json.as_object_mut().unwrap().remove("area");
        assert!(serde_json::from_value::<SceneState>(json).is_err());
        let untagged = serde_json::json!({"phase": 0, "objects_in_area": 0});
        assert!(serde_json::from_value::<SceneState>(untagged).is_err());
    }

    #[test]
    fn the_schema_names_both_tasks_and_every_shape() {
        let text = scene_json_schema().to_string();
        for word in [
            "counting",
            "pouring",
            "box",
            "cylinder",
            "sphere",
            "capsule",
            "convex",
            "objects_in_area",
            "particles_in_cup",
            "robot",
        ] {
            assert!(text.contains(&format!("\"{word}\"")), "schema lacks {word}");
        }
    }

    /// The committed schema (`dataset/src/scene.schema.json`) is the generated one: a change to
    /// the scene types is a format change (bump `FORMAT_VERSION`, then regenerate it with
    /// `UPDATE_SNAPSHOTS=1 cargo test -p phasebench-dataset scene`).
    #[test]
    fn schema_snapshot() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/src/scene.schema.json");
        let rendered = serde_json::to_string_pretty(&scene_json_schema()).unwrap() + "\n";
        if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
            std::fs::write(path, &rendered).unwrap();
        }
        let committed = std::fs::read_to_string(path).unwrap_or_default();
        assert!(
            committed == rendered,
            "{path} differs from the scene types: a format change (see the doc comment)"
        );
    }

    #[test]
    fn rect_contains_its_edges() {
        let r = Rect {
            center: [1.0, 0.0],
            half_size: [0.5, 0.25],
        };
        assert!(r.contains(1.5, 0.25) && r.contains(1.0, 0.0));
        assert!(!r.contains(1.51, 0.0) && !r.contains(1.0, -0.3));
    }
}
