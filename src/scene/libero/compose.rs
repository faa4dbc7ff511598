//! The model LIBERO composes for a tabletop BDDL problem, built on XML trees the way
//! robosuite 1.4.0's `Task` and LIBERO's `Libero_Tabletop_Manipulation` build it: robosuite's
//! `base.xml`, then the arena, the Panda (with its mount and gripper), the objects and the
//! fixtures, each with its name prefix. The qpos layout is LIBERO's, so its states load as
//! they are.

use std::path::{Path, PathBuf};

use xmltree::{Element, XMLNode};

use super::{LiberoError, LiberoRoot, catalog, read};
use crate::bddl::Problem;
use crate::mjcf::tree::{self, attr, elements, elements_mut, numbers, set};

/// The table's full size (x, y, z), metres (LIBERO's tabletop problems).
pub const TABLE_FULL_SIZE_M: [f64; 3] = [1.0, 1.2, 0.05];
/// The table's offset: its top sits at z 0.90.
pub const TABLE_OFFSET_M: [f64; 3] = [0.0, 0.0, 0.9];
/// The table's friction (sliding, torsional, rolling).
pub const TABLE_FRICTION: [f64; 3] = [0.6, 0.005, 0.0001];
/// robosuite's simulation timestep, seconds.
pub const TIMESTEP_SECS: f64 = 0.002;

const ROBOT_COLLISION_RGBA: [f64; 4] = [0.0, 0.5, 0.0, 1.0];
const MOUNT_COLLISION_RGBA: [f64; 4] = [0.5, 0.5, 0.0, 1.0];
const GRIPPER_COLLISION_RGBA: [f64; 4] = [0.0, 0.0, 0.5, 1.0];
const ENVIRONMENT_COLLISION_RGBA: [f64; 4] = [0.5, 0.5, 0.0, 1.0];
/// RethinkMount's top offset (robosuite), metres.
const MOUNT_TOP_OFFSET_M: [f64; 3] = [0.0, 0.0, -0.01];
/// The Panda's joint damping as LIBERO's `MountedPanda` forces it.
const PANDA_DAMPING: [f64; 7] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01];

/// Cameras LIBERO's tabletop problem sets on the arena: `(name, pos, quat wxyz)`.
const CAMERAS: [(&str, [f64; 3], [f64; 4]); 3] = [
    (
        "agentview",
        [0.6586131746834771, 0.0, 1.6103500240372424],
        [
            0.6380177736282349,
            0.3048497438430786,
            0.30484986305236816,
            0.6380177736282349,
        ],
    ),
    ("frontview", [1.0, 0.0, 1.48], [0.56, 0.43, 0.43, 0.56]),
    (
        "galleryview",
        [2.844547668904445, 2.1279684793440667, 3.128616846013882],
        [
            0.42261379957199097,
            0.23374411463737488,
            0.41646939516067505,
            0.7702690958976746,
        ],
    ),
];

/// An object or fixture of the composed model.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// The BDDL instance name, e.g. `akita_black_bowl_1`.
    pub name: String,
    /// Its category, e.g. `akita_black_bowl`.
    pub category: String,
    /// Its root body in the model: `<name>_main`.
    pub root_body: String,
    /// Whether it has a free joint (objects do, fixtures do not).
    pub free: bool,
}

/// A composed LIBERO model.
#[derive(Debug, Clone)]
pub struct Composed {
    /// The MJCF text (absolute asset paths).
    pub xml: String,
    /// The movable objects, in LIBERO's order (qpos order).
    pub objects: Vec<Part>,
    /// The fixtures (no joints of their own), placed at reset.
    pub fixtures: Vec<Part>,
}

/// An MJCF file loaded as robosuite's `MujocoXML` loads it: the standard sections made,
/// defaults inlined, asset files made absolute.
fn load(path: &Path) -> Result<Element, LiberoError> {
    let text = read(path)?;
    let xml_err = |what: String| LiberoError::Xml {
        path: path.to_path_buf(),
        what,
    };
    let mut root = tree::parse(&text).map_err(xml_err)?;
    for tag in [
        "worldbody",
        "actuator",
        "sensor",
        "asset",
        "tendon",
        "equality",
        "contact",
    ] {
        tree::child_or_insert(&mut root, tag);
    }
    tree::inline_defaults(&mut root).map_err(xml_err)?;
    let folder = path.parent().unwrap_or(Path::new("."));
    let folder = std::path::absolute(folder).unwrap_or_else(|_| folder.to_path_buf());
    tree::resolve_asset_files(&mut root, &folder);
    Ok(root)
}

fn section<'e>(root: &'e mut Element, tag: &str) -> &'e mut Element {
    tree::child_or_insert(root, tag)
}

/// Merges `other` into `root` (robosuite's `MujocoXML.merge`): `other`'s worldbody children go
/// under `root`'s worldbody, or under the body `into`; then assets, actuators, sensors,
/// tendons, equalities and contacts.
fn merge(
    root: &mut Element,
    other: &Element,
    into: Option<&str>,
    path: &Path,
) -> Result<(), LiberoError> {
    let bodies: Vec<XMLNode> = elements(other)
        .find(|e| e.name == "worldbody")
        .map(|wb| {
            wb.children
                .iter()
                .filter(|n| n.as_element().is_some())
                .cloned()
                .collect()
        })
        .unwrap_or_default();
    let target =
        match into {
            None => section(root, "worldbody"),
            Some(name) => tree::find_named_mut(section(root, "worldbody"), "body", name)
                .ok_or_else(|| LiberoError::Xml {
                    path: path.to_path_buf(),
                    what: format!("no body `{name}` to merge into"),
                })?,
        };
    target.children.extend(bodies);
    if let Some(asset) = elements(other).find(|e| e.name == "asset") {
        tree::merge_assets(root, asset);
    }
    for tag in ["actuator", "sensor", "tendon", "equality", "contact"] {
        tree::append_section(root, other, tag);
    }
    Ok(())
}

/// The first body of the worldbody (a model's root body).
fn root_body_mut<'e>(root: &'e mut Element, path: &Path) -> Result<&'e mut Element, LiberoError> {
    elements_mut(section(root, "worldbody"))
        .find(|e| e.name == "body")
        .ok_or_else(|| LiberoError::Xml {
            path: path.to_path_buf(),
            what: "no root <body> in <worldbody>".into(),
        })
}

fn vec3(el: &Element, key: &str, path: &Path) -> Result<[f64; 3], LiberoError> {
    let text = attr(el, key).unwrap_or("0 0 0");
    match tree::parse_numbers(text).as_deref() {
        Ok([x, y, z]) => Ok([*x, *y, *z]),
        _ => Err(LiberoError::Xml {
            path: path.to_path_buf(),
            what: format!("`{key}=\"{text}\"` is not 3 numbers"),
        }),
    }
}

/// A robosuite `MujocoXMLModel` (robot, mount, gripper): geoms named by group, names
/// prefixed, collision geoms recoloured. Returns the tree and its root body's `pos`.
fn xml_model(
    path: &Path,
    prefix: &str,
    rgba: &[f64; 4],
) -> Result<(Element, [f64; 3]), LiberoError> {
    let mut root = load(path)?;
    tree::name_geoms_by_group(&mut root);
    let base_offset = vec3(root_body_mut(&mut root, path)?, "pos", path)?;
    tree::add_prefix(&mut root, prefix);
    tree::recolor_collision_geoms(section(&mut root, "worldbody"), rgba, None);
    Ok((root, base_offset))
}

/// LIBERO's `MountedPanda` with robosuite's `RethinkMount` and `PandaGripper`.
fn panda(rs: &Path) -> Result<Element, LiberoError> {
    let robot_path = rs.join("robots/panda/robot.xml");
    let (mut robot, base_offset) = xml_model(&robot_path, "robot0_", &ROBOT_COLLISION_RGBA)?;
    let joints = tree::dof_joints_mut(section(&mut robot, "worldbody"));
    if joints.len() != PANDA_DAMPING.len() {
        return Err(LiberoError::Xml {
            path: robot_path,
            what: format!("the Panda has {} joints, expected 7", joints.len()),
        });
    }
    for (i, joint) in joints.into_iter().enumerate() {
        tree::set_default(joint, "frictionloss", "0.1");
        tree::set_default(joint, "damping", "0.1");
        tree::set_default(joint, "armature", numbers(&[5.0 / (i as f64 + 1.0)]));
        set(joint, "damping", numbers(&[PANDA_DAMPING[i]]));
    }

    let mount_path = rs.join("mounts/rethink_mount.xml");
    let (mut mount, mount_bottom) = xml_model(&mount_path, "mount0_", &MOUNT_COLLISION_RGBA)?;
    let offset: Vec<f64> = (0..3)
        .map(|k| base_offset[k] - MOUNT_TOP_OFFSET_M[k])
        .collect();
    set(
        root_body_mut(&mut mount, &mount_path)?,
        "pos",
        numbers(&offset),
    );
    let robot_root = attr(root_body_mut(&mut robot, &robot_path)?, "name")
        .unwrap_or_default()
        .to_string();
    merge(&mut robot, &mount, Some(&robot_root), &robot_path)?;

    let gripper_path = rs.join("grippers/panda_gripper.xml");
    let (gripper, _) = xml_model(&gripper_path, "gripper0_", &GRIPPER_COLLISION_RGBA)?;
    merge(&mut robot, &gripper, Some("robot0_right_hand"), &robot_path)?;

    // set_base_xpos: the table arena's base position less the robot's bottom offset.
    let xpos = [-0.16 - TABLE_FULL_SIZE_M[0] / 2.0, 0.0, 0.0];
    let bottom: Vec<f64> = (0..3)
        .map(|k| xpos[k] - (mount_bottom[k] - MOUNT_TOP_OFFSET_M[k] + base_offset[k]))
        .collect();
    set(
        root_body_mut(&mut robot, &robot_path)?,
        "pos",
        numbers(&bottom),
    );
    Ok(robot)
}

/// LIBERO's `TableArena` on its tabletop scene, with the problem's cameras.
fn arena(lib: &LiberoRoot) -> Result<Element, LiberoError> {
    let path = lib.assets().join("scenes/libero_tabletop_base_style.xml");
    let mut root = load(&path)?;
    let err = |what: &str| LiberoError::Xml {
        path: path.clone(),
        what: what.to_string(),
    };
    let wb = section(&mut root, "worldbody");
    tree::recolor_collision_geoms(wb, &ENVIRONMENT_COLLISION_RGBA, Some("floor"));
    let half: Vec<f64> = TABLE_FULL_SIZE_M.iter().map(|v| v / 2.0).collect();
    let center = [
        TABLE_OFFSET_M[0],
        TABLE_OFFSET_M[1],
        TABLE_OFFSET_M[2] - half[2],
    ];
    let floor = elements_mut(wb).find(|e| e.name == "geom" && attr(e, "name") == Some("floor"));
    set(
        floor.ok_or_else(|| err("no geom `floor`"))?,
        "pos",
        numbers(&[0.0, 0.0, 0.0]),
    );
    let table = elements_mut(wb)
        .find(|e| e.name == "body" && attr(e, "name") == Some("table"))
        .ok_or_else(|| err("no body `table`"))?;
    set(table, "pos", numbers(&center));
    let mut found = 0;
    for g in elements_mut(table) {
        match attr(g, "name").unwrap_or_default() {
            "table_collision" => {
                set(g, "size", numbers(&half));
                set(g, "friction", numbers(&TABLE_FRICTION));
                found += 1;
            }
            "table_visual" => {
                set(g, "size", numbers(&half));
                found += 1;
            }
            "table_top" => {
                set(g, "pos", numbers(&[0.0, 0.0, half[2]]));
                found += 1;
            }
            name if name.starts_with("table_leg") && name.ends_with("_visual") => {
                let k: usize = name[9..name.len() - 7].parse().unwrap_or(0);
                if !(1..=4).contains(&k) {
                    continue;
                }
                let (dx, dy) = [(0.1, 0.1), (-0.1, 0.1), (-0.1, -0.1), (0.1, -0.1)][k - 1];
                let leg = |h: f64, d: f64| {
                    if h > (d * 2.0f64).abs() {
                        f64::signum(d) * h - d
                    } else {
                        0.0
                    }
                };
                let z = (TABLE_OFFSET_M[2] - half[2]) / 2.0;
                set(g, "pos", numbers(&[leg(half[0], dx), leg(half[1], dy), -z]));
                set(g, "size", numbers(&[0.025, z]));
                found += 1;
            }
            _ => {}
        }
    }
    if found != 7 {
        return Err(err(
            "the table lacks some of table_collision, table_visual, table_top, table_leg1..4_visual",
        ));
    }
    for (name, pos, quat) in CAMERAS {
        let mut cam = None;
        tree::walk_mut(wb, &mut |e| {
            if cam.is_none() && e.name == "camera" && attr(e, "name") == Some(name) {
                set(e, "pos", numbers(&pos));
                set(e, "quat", numbers(&quat));
                cam = Some(());
            }
        });
        if cam.is_none() {
            let mut c = Element::new("camera");
            set(&mut c, "name", name);
            set(&mut c, "pos", numbers(&pos));
            set(&mut c, "quat", numbers(&quat));
            wb.children.push(XMLNode::Element(c));
        }
    }
    for (tex, file) in [
        ("texplane", "light-gray-floor-tile.png"),
        ("tex-wall", "light-gray-plaster.png"),
    ] {
        let asset = section(&mut root, "asset");
        let t = elements_mut(asset)
            .find(|e| e.name == "texture" && attr(e, "name") == Some(tex))
            .ok_or_else(|| err(&format!("no texture `{tex}`")))?;
        let old = attr(t, "file").unwrap_or_default();
        let new = match old.rfind('/') {
            Some(i) => format!("{}/{file}", &old[..i]),
            None => file.to_string(),
        };
        set(t, "file", new);
    }
    Ok(root)
}

/// A LIBERO object (robosuite's `MujocoXMLObject` with `duplicate_collision_geoms=False`):
/// the `object` body renamed `main`, geoms named, the joint and `default_site` appended, every
/// name prefixed with `<name>_`. Returns the body and the object's assets.
fn object(path: &Path, name: &str, free: bool) -> Result<(Element, Element), LiberoError> {
    let mut root = load(path)?;
    let err = |what: String| LiberoError::Xml {
        path: path.to_path_buf(),
        what,
    };
    let outer = root_body_mut(&mut root, path)?;
    let mut body = elements(outer)
        .find(|e| e.name == "body" && attr(e, "name") == Some("object"))
        .cloned()
        .ok_or_else(|| err("no <body name=\"object\"> inside the root body".into()))?;
    set(&mut body, "name", "main");
    let mut i = 0usize;
    let mut bad = None;
    keep_geoms(&mut body, &mut i, &mut bad);
    if let Some(what) = bad {
        return Err(err(what));
    }
    if free {
        let mut j = Element::new("joint");
        set(&mut j, "name", "joint0");
        set(&mut j, "type", "free");
        set(&mut j, "damping", "0.0005");
        body.children.push(XMLNode::Element(j));
    }
    let mut site = Element::new("site");
    for (k, v) in [
        ("pos", "0 0 0"),
        ("size", "0.002 0.002 0.002"),
        ("rgba", "1 0 0 0"),
        ("type", "sphere"),
        ("group", "0"),
        ("name", "default_site"),
    ] {
        set(&mut site, k, v);
    }
    body.children.push(XMLNode::Element(site));
    let prefix = format!("{name}_");
    tree::add_prefix(&mut body, &prefix);
    let mut asset = section(&mut root, "asset").clone();
    tree::add_prefix(&mut asset, &prefix);
    Ok((body, asset))
}

/// Keeps the geoms of groups 0 and 1 below `el` (removing others) and names unnamed ones
/// `g{i}` by their depth-first index among all geoms.
fn keep_geoms(el: &mut Element, i: &mut usize, bad: &mut Option<String>) {
    let mut kept = Vec::with_capacity(el.children.len());
    for mut node in std::mem::take(&mut el.children) {
        if let XMLNode::Element(child) = &mut node {
            if child.name == "geom" {
                let index = *i;
                *i += 1;
                match attr(child, "group").map(str::parse::<i64>) {
                    Some(Ok(0 | 1)) => {
                        tree::set_default(child, "name", format!("g{index}"));
                    }
                    Some(Ok(_)) => continue,
                    _ => {
                        bad.get_or_insert_with(|| {
                            format!("geom #{index} has no integer `group` (LIBERO needs one)")
                        });
                    }
                }
            }
            keep_geoms(child, i, bad);
        }
        kept.push(node);
    }
    el.children = kept;
}

/// The instances of a problem in LIBERO's order: grouped by category in order of first
/// appearance, instances in declaration order.
fn grouped(decls: &[crate::bddl::Declaration]) -> Vec<&crate::bddl::Declaration> {
    let mut cats: Vec<&str> = Vec::new();
    for d in decls {
        if !cats.contains(&d.type_name.as_str()) {
            cats.push(&d.type_name);
        }
    }
    cats.iter()
        .flat_map(|c| decls.iter().filter(move |d| d.type_name == *c))
        .collect()
}

/// Composes the model for a parsed tabletop problem.
pub fn compose(lib: &LiberoRoot, problem: &Problem, bddl: &Path) -> Result<Composed, LiberoError> {
    if !problem
        .name
        .eq_ignore_ascii_case("libero_tabletop_manipulation")
    {
        let arena = problem
            .name
            .to_ascii_lowercase()
            .replace("libero_", "")
            .replace("_manipulation", "");
        return Err(LiberoError::Arena {
            bddl: bddl.to_path_buf(),
            problem: problem.name.clone(),
            arena,
        });
    }
    let rs = lib.robosuite();
    let base_path = rs.join("base.xml");
    let mut world = load(&base_path)?;
    let option = elements_mut(&mut world).find(|e| e.name == "option");
    match option {
        Some(o) => set(o, "timestep", numbers(&[TIMESTEP_SECS])),
        None => {
            return Err(LiberoError::Xml {
                path: base_path,
                what: "no <option>".into(),
            });
        }
    }
    let mut arena = arena(lib)?;
    let robot = panda(&rs)?;

    let parts = |decls: &[crate::bddl::Declaration],
                 fixture: bool|
     -> Result<Vec<(Part, Element, Element)>, LiberoError> {
        let mut out = Vec::new();
        for d in grouped(decls) {
            if fixture && d.type_name == "table" {
                continue;
            }
            let obj_err = |what: String| LiberoError::Object {
                bddl: bddl.to_path_buf(),
                name: d.name.clone(),
                category: d.type_name.clone(),
                what,
            };
            let (file, free) = catalog::lookup(&d.type_name)
                .ok_or_else(|| obj_err("LIBERO registers no object of this category".into()))?;
            let path: PathBuf = lib.assets().join(file);
            if !path.exists() {
                return Err(obj_err(format!(
                    "its file {} is not in LIBERO's published assets",
                    path.display()
                )));
            }
            let (body, asset) = object(&path, &d.name, free && !fixture)?;
            let part = Part {
                name: d.name.clone(),
                category: d.type_name.clone(),
                root_body: format!("{}_main", d.name),
                free: free && !fixture,
            };
            out.push((part, body, asset));
        }
        Ok(out)
    };
    let objects = parts(&problem.objects, false)?;
    let fixtures = parts(&problem.fixtures, true)?;

    // Target zones of the table's regions, appended to the table body.
    let table = tree::find_named_mut(section(&mut arena, "worldbody"), "body", "table")
        .ok_or_else(|| LiberoError::Xml {
            path: lib.assets().join("scenes"),
            what: "no body `table`".into(),
        })?;
    for region in problem.regions.iter().filter(|r| r.target == "main_table") {
        let Some(r) = region.ranges.first() else {
            continue;
        };
        let mut site = Element::new("site");
        let rgba = region.rgba.unwrap_or([0.0, 0.0, 1.0, 0.0]);
        set(&mut site, "name", region.name.clone());
        set(&mut site, "rgba", numbers(&rgba));
        set(
            &mut site,
            "pos",
            numbers(&[(r[2] + r[0]) / 2.0, (r[3] + r[1]) / 2.0, 0.02]),
        );
        set(
            &mut site,
            "size",
            numbers(&[(r[2] - r[0]) / 2.0, (r[3] - r[1]) / 2.0, 0.007]),
        );
        set(&mut site, "quat", "1 0 0 0");
        set(&mut site, "type", "box");
        table.children.push(XMLNode::Element(site));
    }

    merge(&mut world, &arena, None, &base_path)?;
    merge(&mut world, &robot, None, &base_path)?;
    for (_, body, asset) in objects.iter().chain(fixtures.iter()) {
        tree::merge_assets(&mut world, asset);
        section(&mut world, "worldbody")
            .children
            .push(XMLNode::Element(body.clone()));
    }
    let xml = tree::write(&world).map_err(|what| LiberoError::Xml {
        path: base_path,
        what,
    })?;
    Ok(Composed {
        xml,
        objects: objects.into_iter().map(|(p, _, _)| p).collect(),
        fixtures: fixtures.into_iter().map(|(p, _, _)| p).collect(),
    })
}
