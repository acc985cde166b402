use super::*;

#[test]
fn every_family_and_model_generates_a_verified_room_at_every_scale() {
    for family in Family::ALL {
        for model in MODELS {
            for scale in [1.0, 20.0] {
                let g = generate(family, model, scale, 7, 0).unwrap_or_else(|e| panic!("{e}"));
                let report = verify::verify(&g.scenario, &g.witness);
                assert!(report.passed(), "{}: {:?}", g.name, report.failures);
                assert!(
                    crate::fit::check_scenario(&g.scenario).is_none(),
                    "{}",
                    g.name
                );
                let a = g.scenario.arena;
                let longer = (a.max[0] - a.min[0]).max(a.max[1] - a.min[1]);
                assert!((longer - scale).abs() < 0.5 * scale, "{}: {longer}", g.name);
            }
        }
    }
}

#[test]
fn generation_is_deterministic() {
    let a = generate(Family::Gaps, "crooked-egg", 3.0, 11, 2).unwrap();
    let b = generate(Family::Gaps, "crooked-egg", 3.0, 11, 2).unwrap();
    assert_eq!(a.toml, b.toml);
    let c = generate(Family::Gaps, "crooked-egg", 3.0, 12, 2).unwrap();
    assert_ne!(a.toml, c.toml);
}
