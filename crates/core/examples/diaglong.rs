// Scratch diagnostic (not committed): clean long-term errors by behaviour and by phase.
use pushlearn_core::experiments::push::random_pushes;
use pushlearn_core::geometry::pose_distance;
use pushlearn_core::learning::learner::Learner;
use pushlearn_core::learning::params::LearnerParams;
use pushlearn_core::sim::{ObjectKind, Physics, Simulator};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let physics: Physics = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(Physics::Fixed);
    let seed: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1);
    let sim = Simulator::new(ObjectKind::Polyflap, physics.config());
    let train = random_pushes(&sim, 500, seed * 1000 + 1, None);
    let mut params = LearnerParams::default();
    if let Ok(v) = std::env::var("MARGIN") { params.local_maps.clamp_margin = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("MINEV") { params.local_maps.clamp_min_events = v.parse().unwrap(); }
    let mut learner = Learner::new(params);
    learner.set_reference_motors(sim.action_space().reference_motors(4096));
    for (_, t) in train {
        learner.learn(t).unwrap();
        learner.rebuild_stale().unwrap();
    }
    let val = random_pushes(&sim, 150, seed * 1000 + 2, None);
    // behaviour x phase (0: finger moving, 1: finger still): steps, mm, deg, plus end error
    let mut acc = std::collections::BTreeMap::<(String, usize), [f64; 3]>::new();
    let mut slide_t = vec![[0.0f64; 3]; 60];
    let mut ends = std::collections::BTreeMap::<String, [f64; 4]>::new();
    for (_, c) in &val {
        let finger: Vec<_> = c.steps.iter().map(|s| s.finger).collect();
        let f = learner.predict_trajectory(&c.motor_command, &c.steps[0].object, &finger).unwrap();
        let b = format!("{:?}", c.behavior.unwrap());
        let n = c.steps.len();
        for t in 1..n {
            let still = pose_distance(&finger[t - 1], &finger[t]).0 < 1e-6;
            let (dp, da) = pose_distance(&f.objects[t], &c.steps[t].object);
            if b == "Sliding" { let q = &mut slide_t[t.min(59)]; q[0] += 1.0; q[1] += dp * 1e3; q[2] += pose_distance(&c.steps[t-1].object, &c.steps[t].object).0 * 1e3; }
            let e = acc.entry((b.clone(), usize::from(still))).or_default();
            e[0] += 1.0; e[1] += dp * 1e3; e[2] += da.to_degrees();
        }
        let e = ends.entry(b).or_default();
        let (dp, da) = pose_distance(&f.objects[n - 1], &c.steps[n - 1].object);
        e[0] += 1.0; e[1] += dp * 1e3; e[2] += da.to_degrees(); e[3] += n as f64;
    }
    let total: f64 = acc.values().map(|e| e[1]).sum();
    let steps: f64 = acc.values().map(|e| e[0]).sum();
    for ((b, ph), e) in &acc {
        println!("{b} {}: steps {} mean {:.4} mm {:.3} deg, share of the error {:.1}%", if *ph == 0 {"finger moving"} else {"finger still"}, e[0], e[1] / e[0], e[2] / e[0], 100.0 * e[1] / total);
    }
    for (b, e) in &ends {
        println!("{b}: {} trials, last pose {:.4} mm {:.3} deg, {:.1} steps", e[0], e[1] / e[0], e[2] / e[0], e[3] / e[0]);
    }
    println!("all {:.4} mm", total / steps);
    for t in 1..55 { if slide_t[t][0] > 0.0 { print!("t{t}:{:.3}({:.2}) ", slide_t[t][1] / slide_t[t][0], slide_t[t][2] / slide_t[t][0]); } }
    println!();
}
