//! The plan on the bus: `Boundary` ↔ (`ShapeKind` code, area, `[PlanSegment]`), and its guard
//! profile ↔ (`GuardHeader`, `[f32]`).

use crate::boundary::{Boundary, BoundaryError, Segment};
use crate::guard::GuardProfile;
use crate::shapes::ShapeModel;
use bus::{GuardHeader, PlanSegment, ShapeKind};

/// The model's wire code and area constant (0 for the free ellipse).
pub fn model_code(model: &ShapeModel) -> (u32, f64) {
    match *model {
        ShapeModel::Ellipse => (ShapeKind::Ellipse.code(), 0.0),
        ShapeModel::ConstantAreaEllipse { area } => (ShapeKind::ConstantAreaEllipse.code(), area),
        ShapeModel::RotatedEllipse { area } => (ShapeKind::RotatedEllipse.code(), area),
        ShapeModel::CrookedEgg { area } => (ShapeKind::CrookedEgg.code(), area),
    }
}

/// The segments as sent.
pub fn to_wire(boundary: &Boundary) -> Vec<PlanSegment> {
    boundary
        .segments()
        .iter()
        .map(|s| PlanSegment {
            t0: s.t0,
            duration: s.duration,
            q: s.q,
            qd: s.qd,
            u: s.u,
        })
        .collect()
}

/// Rebuilds (and re-validates) a boundary from the wire.
pub fn from_wire(code: u32, area: f64, segments: &[PlanSegment]) -> Result<Boundary, String> {
    let model = match ShapeKind::try_from(code) {
        Ok(ShapeKind::Ellipse) => ShapeModel::Ellipse,
        Ok(ShapeKind::ConstantAreaEllipse) => ShapeModel::ConstantAreaEllipse { area },
        Ok(ShapeKind::RotatedEllipse) => ShapeModel::RotatedEllipse { area },
        Ok(ShapeKind::CrookedEgg) => ShapeModel::CrookedEgg { area },
        Err(_) => return Err(format!("unknown shape model code {code}")),
    };
    let segs = segments
        .iter()
        .map(|s| Segment {
            t0: s.t0,
            duration: s.duration,
            q: s.q,
            qd: s.qd,
            u: s.u,
        })
        .collect();
    Boundary::new(model, segs).map_err(|e: BoundaryError| e.to_string())
}

/// The guard profile of plan `plan_id` as sent. Its values are f32 already (the planner
/// rounds them), so nothing changes on the way.
pub fn guard_to_wire(profile: &GuardProfile, plan_id: u64) -> (GuardHeader, Vec<f32>) {
    let header = GuardHeader {
        plan_id,
        speedup: profile.speedup,
        t0: profile.t0,
        dt: profile.dt,
        cells: profile.cells as u32,
        value_count: profile.values.len() as u32,
    };
    (header, profile.values.iter().map(|&v| v as f32).collect())
}

/// Rebuilds (and validates) a guard profile from the wire.
pub fn guard_from_wire(header: &GuardHeader, values: &[f32]) -> Result<GuardProfile, String> {
    if header.value_count as usize != values.len() {
        return Err(format!(
            "guard profile: the header counts {} values, the payload has {}",
            header.value_count,
            values.len()
        ));
    }
    let profile = GuardProfile {
        speedup: header.speedup,
        t0: header.t0,
        dt: header.dt,
        cells: header.cells as usize,
        values: values.iter().map(|&v| f64::from(v)).collect(),
    };
    profile.validate().map_err(|e| e.to_string())?;
    Ok(profile)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guard_round_trip_and_bad_profiles() {
        let p = GuardProfile {
            speedup: 2.0,
            t0: 1.0,
            dt: 0.25,
            cells: 4,
            values: vec![0.0, 0.5, 1.0, 0.25, 0.125, 0.0, 0.0, 1.0],
        };
        let (h, v) = guard_to_wire(&p, 7);
        assert_eq!(h.plan_id, 7);
        assert_eq!(guard_from_wire(&h, &v).unwrap(), p);
        assert!(guard_from_wire(&h, &v[1..]).is_err());
        let mut bad = v.clone();
        bad[2] = f32::NAN;
        assert!(guard_from_wire(&h, &bad).is_err());
        let zero = GuardHeader { dt: 0.0, ..h };
        assert!(guard_from_wire(&zero, &v).is_err());
    }

    #[test]
    fn round_trip() {
        let seg = Segment {
            t0: 0.0,
            duration: 2.0,
            q: [0.3, 0.1, 0.2, 0.5],
            qd: [0.0, 0.1, 0.0, 0.0],
            u: [0.0; 4],
        };
        let b = Boundary::new(ShapeModel::RotatedEllipse { area: 0.1 }, vec![seg]).unwrap();
        let (code, area) = model_code(b.model());
        assert_eq!(from_wire(code, area, &to_wire(&b)).unwrap(), b);
        assert!(from_wire(9, 0.1, &to_wire(&b)).is_err());
    }
}
