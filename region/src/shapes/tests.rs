use super::*;

fn models() -> Vec<(ShapeModel, Vec<Config>)> {
    vec![
        (
            ShapeModel::Ellipse,
            vec![[0.3, 0.2, 0.1, -0.4], [1.5, 0.05, 2.0, 1.0]],
        ),
        (
            ShapeModel::ConstantAreaEllipse { area: 0.2 },
            vec![[0.3, 0.1, -0.4, 0.0], [0.07, 1.0, 2.0, 0.0]],
        ),
        (
            ShapeModel::RotatedEllipse { area: 0.2 },
            vec![[0.3, 0.1, -0.4, 0.7], [0.5, 1.0, 2.0, -2.5]],
        ),
        (
            ShapeModel::CrookedEgg { area: 0.15 },
            vec![
                [-3.7, 0.2, 0.3, 0.0],
                [-2.5, 0.2, 0.3, 0.0],
                [-0.4, 0.0, 0.0, 0.0],
                [0.9, 1.0, -1.0, 0.0],
                [3.3, 0.5, 0.5, 0.0],
            ],
        ),
    ]
}

fn close(a: Vector2<f64>, b: Vector2<f64>, tol: f64) -> bool {
    (a - b).norm() <= tol * (1.0 + b.norm())
}

/// Analytic derivatives against central differences of the independent quantity.
#[test]
fn derivatives_match_finite_differences() {
    let h = 1e-6;
    for (model, qs) in models() {
        for q in qs {
            for i in 0..37 {
                let s = (i as f64 + 0.31) / 37.0;
                let e = model.eval(s, &q).unwrap();
                let ep = model.eval_unchecked(s + h, &q);
                let em = model.eval_unchecked(s - h, &q);
                assert!(
                    close(e.ds, (ep.p - em.p) / (2.0 * h), 1e-7),
                    "{model:?} ds at {s}"
                );
                assert!(
                    close(e.dss, (ep.ds - em.ds) / (2.0 * h), 1e-7),
                    "{model:?} dss at {s}"
                );
                for j in 0..model.dof() {
                    let (mut qp, mut qm) = (q, q);
                    qp[j] += h;
                    qm[j] -= h;
                    let (fp, fm) = (model.eval_unchecked(s, &qp), model.eval_unchecked(s, &qm));
                    assert!(
                        close(e.dq[j], (fp.p - fm.p) / (2.0 * h), 1e-7),
                        "{model:?} dq{j}"
                    );
                    assert!(
                        close(e.dsdq[j], (fp.ds - fm.ds) / (2.0 * h), 1e-7),
                        "{model:?} dsdq{j} at s={s}"
                    );
                }
                for j in model.dof()..MAX_DOF {
                    assert_eq!(e.dq[j], Vector2::zeros());
                }
            }
        }
    }
}

/// Area and centroid by Green's theorem from Φ and the analytic Φ_s: A = ½∮(x y_s − y x_s) ds,
/// A·c = (½∮x² y_s ds, −½∮y² x_s ds). The integrands are smooth and 1-periodic in s, so the
/// rectangle rule on `n` points converges faster than any power of n.
fn green(model: &ShapeModel, q: &Config, n: usize) -> (f64, Vector2<f64>) {
    let (mut area, mut moment) = (0.0, Vector2::zeros());
    for i in 0..n {
        let e = model.eval_unchecked(i as f64 / n as f64, q);
        let (p, d) = (e.p, e.ds);
        area += 0.5 * (p.x * d.y - p.y * d.x);
        moment += Vector2::new(0.5 * p.x * p.x * d.y, -0.5 * p.y * p.y * d.x);
    }
    (area / n as f64, moment / area)
}

/// The closed-form area and centroid agree with Green's theorem on the curve, and the positive
/// area says the curve runs counter-clockwise.
#[test]
fn area_and_centroid_match_greens_theorem() {
    for (model, qs) in models() {
        for q in qs {
            let (area, c) = green(&model, &q, 4096);
            assert!(area > 0.0, "{model:?} must run counter-clockwise");
            assert!(
                (area - model.area(&q)).abs() <= 1e-12 * model.area(&q),
                "{model:?} {q:?}: {area}"
            );
            assert!(
                (c - model.centroid(&q)).norm() <= 1e-12 * (1.0 + c.norm()),
                "{model:?} {q:?}: {c:?}"
            );
        }
    }
}

/// Erratum E2: the corrected Eq. (10) is a rotation of Eq. (9).
#[test]
fn rotated_ellipse_is_a_rotation() {
    let area = 0.2;
    let (rot, flat) = (
        ShapeModel::RotatedEllipse { area },
        ShapeModel::ConstantAreaEllipse { area },
    );
    let b = area / (PI * 0.3);
    for i in 0..16 {
        let s = i as f64 / 16.0;
        let p0 = rot.point(s, &[0.3, 1.0, 2.0, 0.0]);
        assert!(close(p0, flat.point(s, &[0.3, 1.0, 2.0, 0.0]), 1e-15));
        // At φ = π/2 the a-axis points along +y.
        let p = rot.point(s, &[0.3, 1.0, 2.0, PI / 2.0]);
        let t = 2.0 * PI * s;
        assert!(close(
            p,
            Vector2::new(1.0 - b * t.sin(), 2.0 + 0.3 * t.cos()),
            1e-12
        ));
        // Every point stays on the ellipse of semi-axes (a, b) in the rotated frame.
        let phi = 0.7;
        let d = rot.point(s, &[0.3, 1.0, 2.0, phi]) - Vector2::new(1.0, 2.0);
        let (u, v) = (
            d.x * phi.cos() + d.y * phi.sin(),
            -d.x * phi.sin() + d.y * phi.cos(),
        );
        assert!(((u / 0.3).powi(2) + (v / b).powi(2) - 1.0).abs() < 1e-12);
    }
}

/// Erratum E4: (c0, c1) is continuous and C¹ in q0 at every branch joint, including the wrap
/// from q0 = 4 to q0 = −4, and stays on c0² + c1² = 2.
#[test]
fn egg_coefficients_are_c1_across_branch_joints() {
    let eps = 1e-9;
    for joint in [-2.0, 0.0, 2.0] {
        let ((a0, a1), (da0, da1)) = crooked_egg::coefficients(joint - eps);
        let ((b0, b1), (db0, db1)) = crooked_egg::coefficients(joint);
        assert!(
            (a0 - b0).abs() < 1e-8 && (a1 - b1).abs() < 1e-8,
            "jump at {joint}"
        );
        assert!(
            (da0 - db0).abs() < 1e-6 && (da1 - db1).abs() < 1e-6,
            "kink at {joint}"
        );
    }
    let ((a0, a1), (da0, da1)) = crooked_egg::coefficients(4.0);
    let ((b0, b1), (db0, db1)) = crooked_egg::coefficients(-4.0);
    assert!((a0 - b0).abs() < 1e-15 && (a1 - b1).abs() < 1e-15);
    assert!((da0 - db0).abs() < 1e-12 && (da1 - db1).abs() < 1e-12);
    for i in 0..=800 {
        let q0 = -4.0 + i as f64 / 100.0;
        let ((c0, c1), _) = crooked_egg::coefficients(q0);
        assert!((c0 * c0 + c1 * c1 - 2.0).abs() < 1e-12);
    }
    // The whole curve moves continuously too: points at a joint agree from both sides.
    let model = ShapeModel::CrookedEgg { area: 0.1 };
    for joint in [-2.0, 0.0, 2.0] {
        for i in 0..20 {
            let s = i as f64 / 20.0;
            let a = model.point(s, &[joint - eps, 0.0, 0.0, 0.0]);
            let b = model.point(s, &[joint, 0.0, 0.0, 0.0]);
            assert!((a - b).norm() < 1e-8);
        }
    }
}

/// Erratum E3: with θ = πs the curve is traced once, so s and s + ½ are different points and the
/// shoelace area of the printed θ = 2πs curve would be double-counted.
#[test]
fn egg_is_traced_once() {
    let model = ShapeModel::CrookedEgg { area: 0.1 };
    let q = [0.5, 0.0, 0.0, 0.0];
    let (min_gap, _) = (0..100).fold((f64::MAX, 0), |(m, _), i| {
        let s = i as f64 / 200.0 + 0.001;
        (
            m.min((model.point(s, &q) - model.point(s + 0.5, &q)).norm()),
            0,
        )
    });
    assert!(min_gap > 1e-3, "s and s+1/2 coincide ({min_gap})");
    // With the scaled coefficients (C0, C1) the enclosed area is 5π/32 (C0² + C1²), half the
    // printed 5π/16 (C0² + C1²).
    let k = crooked_egg::scale(0.1);
    let ((c0, c1), _) = crooked_egg::coefficients(q[0]);
    let printed = 5.0 * PI / 16.0 * ((k * c0).powi(2) + (k * c1).powi(2));
    assert!((green(&model, &q, 4096).0 - printed / 2.0).abs() < 1e-12);
}

/// Zero parametric speed exactly where c0 or c1 vanishes.
#[test]
fn egg_has_zero_speed_at_the_singular_forms() {
    let model = ShapeModel::CrookedEgg { area: 0.1 };
    for (q0, s) in [(-1.0, 0.0), (3.0, 0.0), (1.0, 0.5), (-3.0, 0.5)] {
        let e = model.eval(s, &[q0, 0.0, 0.0, 0.0]).unwrap();
        assert!(e.ds.norm() < 1e-12, "q0 = {q0}: |Φ_s| = {}", e.ds.norm());
    }
    let e = model.eval(0.0, &[0.5, 0.0, 0.0, 0.0]).unwrap();
    assert!(e.ds.norm() > 0.1);
}

#[test]
fn out_of_range_parameters_are_typed_errors() {
    let e = ShapeModel::ConstantAreaEllipse { area: 0.2 };
    assert_eq!(
        e.eval(0.0, &[0.0, 0.0, 0.0, 0.0]),
        Err(ShapeError::NonPositiveAxis {
            index: 0,
            value: 0.0
        })
    );
    assert!(matches!(
        e.eval(0.0, &[0.2, f64::NAN, 0.0, 0.0]),
        Err(ShapeError::NotFinite { index: 1, .. })
    ));
    assert!(matches!(
        ShapeModel::Ellipse.eval(0.0, &[0.2, -1.0, 0.0, 0.0]),
        Err(ShapeError::NonPositiveAxis { index: 1, .. })
    ));
    let egg = ShapeModel::CrookedEgg { area: 0.2 };
    assert_eq!(
        egg.eval(0.0, &[4.5, 0.0, 0.0, 0.0]),
        Err(ShapeError::EggFormOutOfRange { value: 4.5 })
    );
    assert!(egg.eval(0.0, &[4.0, 0.0, 0.0, 0.0]).is_ok());
    assert!(matches!(
        ShapeModel::CrookedEgg { area: -1.0 }.eval(0.0, &[0.0; 4]),
        Err(ShapeError::BadArea { .. })
    ));
    assert!(matches!(
        egg.config(&[1.0, 2.0]),
        Err(ShapeError::WrongDof {
            expected: 3,
            got: 2,
            ..
        })
    ));
}
