//! Unit tests on the provisioned LIBERO tree (they fail under `CI=true` when it is missing).

use super::*;
use crate::scene::libero::world::LiberoTask;

fn lib() -> Option<LiberoRoot> {
    match LiberoRoot::locate() {
        Ok(l) => Some(l),
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => panic!("{e}"),
        Err(e) => {
            eprintln!("skipped: {e}");
            None
        }
    }
}

#[test]
fn spatial_tasks_compose_with_libero_qpos_layout() {
    let Some(lib) = lib() else { return };
    for t in 0..10 {
        let task = LiberoTask::load(&lib, "libero_spatial", t).unwrap();
        let m = &task.model;
        let (nq, nv) = (m.ffi().nq as usize, m.ffi().nv as usize);
        let states = task.init_states(&lib).unwrap();
        assert_eq!(states.rows.len(), INITS);
        assert_eq!(
            states.rows[0].len(),
            1 + nq + nv,
            "task {t}: nq {nq} nv {nv}"
        );
    }
}

/// Dev aid: compares the composed model with a model LIBERO dumped (`SAFECAST_PEER_XML`).
#[test]
#[ignore]
fn compare_with_peer_dump() {
    use mujoco_rs::prelude::{MjModel, MjtObjBase};
    let lib = LiberoRoot::locate().unwrap();
    let task: usize = std::env::var("SAFECAST_PEER_TASK")
        .map(|s| s.parse().unwrap())
        .unwrap_or(0);
    let ours = LiberoTask::load(&lib, "libero_spatial", task).unwrap();
    let peer = MjModel::from_xml(std::env::var("SAFECAST_PEER_XML").unwrap()).unwrap();
    let a = &ours.model;
    let b = &peer;
    macro_rules! cmp {
        ($($f:ident),*) => {$( println!("{:10} ours {:6} peer {:6}", stringify!($f), a.ffi().$f, b.ffi().$f); )*};
    }
    cmp!(
        nq, nv, nu, nbody, njnt, ngeom, nsite, ncam, nlight, nmesh, ntex, nmat, nsensor, nmeshvert,
        nmeshface
    );
    let nb = a.ffi().nbody.min(b.ffi().nbody) as usize;
    for i in 0..nb {
        let na = a.id_to_name(MjtObjBase::mjOBJ_BODY, i).unwrap_or_default();
        let nbn = b.id_to_name(MjtObjBase::mjOBJ_BODY, i).unwrap_or_default();
        let d: f64 = (0..3)
            .map(|k| (a.body_pos()[i][k] - b.body_pos()[i][k]).abs())
            .sum::<f64>()
            + (0..4)
                .map(|k| (a.body_quat()[i][k] - b.body_quat()[i][k]).abs())
                .sum::<f64>();
        let dm = (a.body_mass()[i] - b.body_mass()[i]).abs();
        if na != nbn || d > 1e-5 || dm > 1e-6 {
            println!(
                "body {i}: {na} vs {nbn} pose diff {d:.2e} mass {} vs {}",
                a.body_mass()[i],
                b.body_mass()[i]
            );
        }
    }
    let ng = a.ffi().ngeom.min(b.ffi().ngeom) as usize;
    let mut shown = 0;
    for i in 0..ng {
        let na = a.id_to_name(MjtObjBase::mjOBJ_GEOM, i).unwrap_or_default();
        let nbn = b.id_to_name(MjtObjBase::mjOBJ_GEOM, i).unwrap_or_default();
        let mut d = 0.0;
        for k in 0..3 {
            d += (a.geom_size()[i][k] - b.geom_size()[i][k]).abs()
                + (a.geom_pos()[i][k] - b.geom_pos()[i][k]).abs();
            d += (a.geom_friction()[i][k] - b.geom_friction()[i][k]).abs();
        }
        for k in 0..4 {
            d += (a.geom_rgba()[i][k] - b.geom_rgba()[i][k]).abs() as f64;
        }
        let same = a.geom_contype()[i] == b.geom_contype()[i]
            && a.geom_group()[i] == b.geom_group()[i]
            && a.geom_matid()[i] == b.geom_matid()[i];
        if (na != nbn || d > 1e-4 || !same) && shown < 30 {
            shown += 1;
            println!(
                "geom {i}: {na} vs {nbn} diff {d:.2e} same {same} rgba {:?} vs {:?}",
                a.geom_rgba()[i],
                b.geom_rgba()[i]
            );
        }
    }
    for i in 0..a.ffi().nsite.min(b.ffi().nsite) as usize {
        let na = a.id_to_name(MjtObjBase::mjOBJ_SITE, i).unwrap_or_default();
        if a.site_rgba()[i] != b.site_rgba()[i] {
            println!(
                "site {na}: rgba {:?} vs {:?}",
                a.site_rgba()[i],
                b.site_rgba()[i]
            );
        }
    }
    for i in 0..a.ffi().njnt.min(b.ffi().njnt) as usize {
        let na = a.id_to_name(MjtObjBase::mjOBJ_JOINT, i).unwrap_or_default();
        let da = a.jnt_dofadr()[i] as usize;
        if (a.dof_damping()[da] - b.dof_damping()[da]).abs() > 1e-9
            || (a.dof_armature()[da] - b.dof_armature()[da]).abs() > 1e-9
            || (a.dof_frictionloss()[da] - b.dof_frictionloss()[da]).abs() > 1e-9
        {
            println!(
                "joint {na}: damping {} vs {} armature {} vs {} fl {} vs {}",
                a.dof_damping()[da],
                b.dof_damping()[da],
                a.dof_armature()[da],
                b.dof_armature()[da],
                a.dof_frictionloss()[da],
                b.dof_frictionloss()[da]
            );
        }
    }
    for i in 0..a.ffi().ncam.min(b.ffi().ncam) as usize {
        println!(
            "cam {:?} {:?} {:?} vs {:?} {:?}",
            a.id_to_name(MjtObjBase::mjOBJ_CAMERA, i),
            a.cam_pos()[i],
            a.cam_quat()[i],
            b.cam_pos()[i],
            b.cam_quat()[i]
        );
    }
    println!(
        "opt ts {} {} impratio {} {} cone {} {}",
        a.opt().timestep,
        b.opt().timestep,
        a.opt().impratio,
        b.opt().impratio,
        a.opt().cone,
        b.opt().cone
    );
}
