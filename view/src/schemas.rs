//! The view channels' JSON schemas: Foxglove's well-known `foxglove.SceneUpdate` and
//! `foxglove.PosesInFrame` (written after Foxglove's published message definitions, with the
//! primitives Perimeter draws; Foxglove recognises them by name with `jsonschema` encoding), and
//! Perimeter's own flat figures for the Plot panel.

use serde_json::{Value, json};

fn object(title: &str, properties: Value, required: &[&str]) -> Value {
    json!({"title": title, "type": "object", "properties": properties, "required": required})
}

fn number() -> Value {
    json!({"type": "number"})
}

fn time() -> Value {
    object(
        "time",
        json!({"sec": {"type": "integer", "minimum": 0},
               "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}),
        &["sec", "nsec"],
    )
}

fn duration() -> Value {
    object(
        "duration",
        json!({"sec": {"type": "integer"},
               "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}),
        &["sec", "nsec"],
    )
}

fn vector3(title: &str) -> Value {
    object(
        title,
        json!({"x": number(), "y": number(), "z": number()}),
        &["x", "y", "z"],
    )
}

fn quaternion() -> Value {
    object(
        "foxglove.Quaternion",
        json!({"x": number(), "y": number(), "z": number(), "w": number()}),
        &["x", "y", "z", "w"],
    )
}

fn pose() -> Value {
    object(
        "foxglove.Pose",
        json!({"position": vector3("foxglove.Vector3"), "orientation": quaternion()}),
        &["position", "orientation"],
    )
}

fn color() -> Value {
    let unit = json!({"type": "number", "minimum": 0, "maximum": 1});
    object(
        "foxglove.Color",
        json!({"r": unit, "g": unit, "b": unit, "a": unit}),
        &["r", "g", "b", "a"],
    )
}

fn array(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

fn primitive(title: &str, mut properties: Value, required: &[&str]) -> Value {
    properties["pose"] = pose();
    properties["color"] = color();
    object(title, properties, required)
}

fn scene_entity() -> Value {
    let line_type = json!({"title": "foxglove.LineType", "oneOf": [
        {"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1},
        {"title": "LINE_LIST", "const": 2}]});
    let unused = json!({"type": "array", "maxItems": 0, "description": "not drawn by Perimeter"});
    object(
        "foxglove.SceneEntity",
        json!({
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": duration(),
            "frame_locked": {"type": "boolean"},
            "metadata": array(object("foxglove.KeyValuePair",
                json!({"key": {"type": "string"}, "value": {"type": "string"}}), &["key", "value"])),
            "arrows": array(primitive("foxglove.ArrowPrimitive",
                json!({"shaft_length": number(), "shaft_diameter": number(),
                       "head_length": number(), "head_diameter": number()}),
                &["pose", "shaft_length", "shaft_diameter", "head_length", "head_diameter", "color"])),
            "cubes": unused,
            "spheres": array(primitive("foxglove.SpherePrimitive",
                json!({"size": vector3("foxglove.Vector3")}), &["pose", "size", "color"])),
            "cylinders": array(primitive("foxglove.CylinderPrimitive",
                json!({"size": vector3("foxglove.Vector3"), "bottom_scale": number(), "top_scale": number()}),
                &["pose", "size", "bottom_scale", "top_scale", "color"])),
            "lines": array(primitive("foxglove.LinePrimitive",
                json!({"type": line_type, "thickness": number(), "scale_invariant": {"type": "boolean"},
                       "points": array(vector3("foxglove.Point3")), "colors": array(color()),
                       "indices": array(json!({"type": "integer", "minimum": 0}))}),
                &["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"])),
            "triangles": array(primitive("foxglove.TriangleListPrimitive",
                json!({"points": array(vector3("foxglove.Point3")), "colors": array(color()),
                       "indices": array(json!({"type": "integer", "minimum": 0}))}),
                &["pose", "points", "color", "colors", "indices"])),
            "texts": array(primitive("foxglove.TextPrimitive",
                json!({"billboard": {"type": "boolean"}, "font_size": number(),
                       "scale_invariant": {"type": "boolean"}, "text": {"type": "string"}}),
                &["pose", "billboard", "font_size", "scale_invariant", "color", "text"])),
            "models": unused,
        }),
        &[
            "timestamp",
            "frame_id",
            "id",
            "lifetime",
            "frame_locked",
            "metadata",
            "arrows",
            "cubes",
            "spheres",
            "cylinders",
            "lines",
            "triangles",
            "texts",
            "models",
        ],
    )
}

/// `foxglove.SceneUpdate`: entities to add or replace, entities to delete.
pub fn scene_update() -> Value {
    let deletion = object(
        "foxglove.SceneEntityDeletion",
        json!({"timestamp": time(),
               "type": {"oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
               "id": {"type": "string"}}),
        &["timestamp", "type", "id"],
    );
    object(
        "foxglove.SceneUpdate",
        json!({"deletions": array(deletion), "entities": array(scene_entity())}),
        &["deletions", "entities"],
    )
}

/// `foxglove.PosesInFrame`: the robots' poses in the world frame.
pub fn poses_in_frame() -> Value {
    object(
        "foxglove.PosesInFrame",
        json!({"timestamp": time(), "frame_id": {"type": "string"}, "poses": array(pose())}),
        &["timestamp", "frame_id", "poses"],
    )
}

/// `perimeter.RobotFigures`: one robot's speed, and while the plan runs its tracking error and
/// the gaps to its neighbours along the boundary (fractions of L(t)/N: 1 is even spacing).
pub fn robot_figures() -> Value {
    object(
        "perimeter.RobotFigures",
        json!({"robot": {"type": "integer", "minimum": 0},
               "speed_m_s": {"type": "number", "minimum": 0},
               "plan_time_s": number(),
               "tracking_error_m": {"type": "number", "minimum": 0},
               "gap_ahead": {"type": "number", "minimum": 0},
               "gap_behind": {"type": "number", "minimum": 0}}),
        &["robot", "speed_m_s"],
    )
}

/// `perimeter.HopLatency`: one frame's way to one robot's link, per hop (µs).
pub fn hop_latency() -> Value {
    let us = json!({"type": "number", "minimum": 0});
    object(
        "perimeter.HopLatency",
        json!({"robot": {"type": "integer", "minimum": 0},
               "frame": {"type": "integer", "minimum": 0},
               "capture_to_bridge_us": us, "bridge_to_tracker_us": us, "tracker_us": us,
               "tracker_to_driver_us": us, "driver_to_wire_us": us, "end_to_end_us": us}),
        &[
            "robot",
            "frame",
            "capture_to_bridge_us",
            "bridge_to_tracker_us",
            "tracker_us",
            "tracker_to_driver_us",
            "driver_to_wire_us",
            "end_to_end_us",
        ],
    )
}
