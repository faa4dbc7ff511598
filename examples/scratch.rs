use nalgebra::{UnitQuaternion, Vector3};
use safecast::render::{Channels, RenderProfile, Renderer};
use safecast::scene::{AssetLibrary, ExtraAssets, Placed, VisualQuality};
use safecast::sim::Sim;

fn main() -> anyhow::Result<()> {
    let lib = AssetLibrary::bundled();
    let placed = vec![
        Placed {
            name: "akita_black_bowl_1".into(),
            fragment: "objects/akita_black_bowl.xml".into(),
            pos_m: Vector3::new(-0.05, 0.2, 0.902),
            quat: UnitQuaternion::identity(),
        },
        Placed {
            name: "plate_1".into(),
            fragment: "objects/plate.xml".into(),
            pos_m: Vector3::new(0.06, 0.2, 0.902),
            quat: UnitQuaternion::identity(),
        },
    ];
    let xml = lib.compose(
        &Vector3::new(-0.66, 0.0, 0.912),
        &placed,
        &VisualQuality::default(),
        &ExtraAssets::default(),
    )?;
    let mut sim = Sim::from_xml(&xml)?;
    let t = std::time::Instant::now();
    for _ in 0..50 {
        sim.step_action(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])?;
    }
    println!("50 steps {:?} tool {:?}", t.elapsed(), sim.tool_pos_m());
    for _ in 0..20 {
        sim.step_action(&[0.5, 0.0, -0.3, 0.0, 0.0, 0.0, -1.0])?;
    }
    println!("tool after move {:?}", sim.tool_pos_m());
    let model = sim.model_arc();
    let mut r = Renderer::new(&model, 256, RenderProfile::Fast)?;
    let cam = Renderer::camera_id(&model, "agentview")?;
    let f = r.render(
        sim.data_mut(),
        cam,
        Channels {
            depth: true,
            segmentation: true,
        },
    )?;
    std::fs::write("/tmp/agentview.png", f.to_png()?)?;
    let cam2 = Renderer::camera_id(&model, "eye_in_hand")?;
    let f2 = r.render(sim.data_mut(), cam2, Channels::default())?;
    std::fs::write("/tmp/wrist.png", f2.to_png()?)?;
    let t = std::time::Instant::now();
    for _ in 0..50 {
        r.render(sim.data_mut(), cam, Channels::default())?;
    }
    println!(
        "render 256: {:?}/frame, device {}",
        t.elapsed() / 50,
        r.device()
    );
    Ok(())
}
