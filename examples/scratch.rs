use safecast::rollout::expert;
use safecast::scene::{self, AssetLibrary, SceneOptions};
use safecast::task::TaskRegistry;
fn main() -> anyhow::Result<()> {
    let t: usize = std::env::args().nth(1).unwrap_or("6".into()).parse()?;
    let reg = TaskRegistry::load_default()?;
    let task = &reg.tasks[t];
    let lib = AssetLibrary::bundled();
    let mut sc = scene::build(
        &lib,
        &task.name,
        &task.problem,
        std::env::var("INIT")
            .map(|v| v.parse().unwrap())
            .unwrap_or(0),
        &SceneOptions::default(),
    )?;
    for _ in 0..10 {
        sc.sim.step_action(&safecast::sim::SETTLE_ACTION)?;
    }
    let mut ex = expert::for_scene(&sc).unwrap();
    if let Ok(a) = std::env::var("AXIS") {
        let v: Vec<f64> = a.split(",").map(|x| x.parse().unwrap()).collect();
        ex = expert::ScriptedExpert::new(
            sc.bodies.get("akita_black_bowl_1").unwrap(),
            sc.bodies.get("plate_1").unwrap(),
            nalgebra::Vector3::new(v[0], v[1], 0.0),
        );
    }
    println!("{:?}", ex);
    let bowl = sc.bodies.get("akita_black_bowl_1").unwrap();
    println!("bowl {:?}", sc.sim.body_pos_m(bowl).as_slice());
    for step in 0..220 {
        let a = ex.act(&sc.sim);
        sc.sim.step_action(&a)?;
        if step % 10 == 0 {
            let p = sc.sim.tool_pos_m();
            let b = sc.sim.body_pos_m(bowl);
            println!(
                "{step:3} tcp {:.3} {:.3} {:.3} bowl {:.3} {:.3} {:.3} fing {:.4?} a {:.2?}",
                p.x,
                p.y,
                p.z,
                b.x,
                b.y,
                b.z,
                sc.sim.finger_qpos(),
                &a[..3]
            );
        }
    }
    Ok(())
}
