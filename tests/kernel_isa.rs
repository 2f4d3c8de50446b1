//! The AVX2 build of the pair kernel must give the same bits as the baseline (SSE2)
//! build: same IEEE 754 operations in the same order, no fused multiply-adds.

mod common;

use dustcal::effects::Effects;
use nalgebra::Vector3;

/// Positions, velocities, angular velocities and the ledger total after the run.
type State = (Vec<Vector3<f64>>, Vec<Vector3<f64>>, Vec<Vector3<f64>>, f64);

fn run(baseline: bool) -> State {
    dustcal::kernel::force_baseline_kernel(baseline);
    let fx = Effects {
        ledger: true,
        ..Effects::default()
    };
    let mut sim = common::bam_simulation(1500, 3, fx);
    // Kick the cake so that every spring and limit works.
    sim.set_velocities(common::index_kick(sim.len(), 200.0));
    for _ in 0..300 {
        sim.step().unwrap();
    }
    dustcal::kernel::force_baseline_kernel(false);
    (
        sim.pos.clone(),
        sim.vel.clone(),
        sim.omega.clone(),
        sim.ledger.total(),
    )
}

#[test]
fn avx2_and_baseline_kernels_give_the_same_bits() {
    let a = run(true);
    let b = run(false);
    let bits = |v: &[Vector3<f64>]| -> Vec<u64> {
        v.iter()
            .flat_map(|x| x.iter().map(|c| c.to_bits()))
            .collect()
    };
    assert_eq!(bits(&a.0), bits(&b.0), "positions differ");
    assert_eq!(bits(&a.1), bits(&b.1), "velocities differ");
    assert_eq!(bits(&a.2), bits(&b.2), "angular velocities differ");
    assert_eq!(a.3.to_bits(), b.3.to_bits(), "ledger totals differ");
    // The kick really moved the cake (the comparison is not of a resting state).
    let moved = a.1.iter().filter(|v| v.norm() > 1.0).count();
    assert!(moved > 100, "only {moved} grains move faster than 1 cm/s");
}
