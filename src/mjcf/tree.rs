//! MJCF as an XML tree (`xmltree`): the operations robosuite and LIBERO apply when they
//! compose a model from its parts. Pure: the caller reads the files.

use std::path::Path;

use xmltree::{Element, EmitterConfig, XMLNode};

/// Attributes that hold a MuJoCo element name or a reference to one (robosuite's
/// `MUJOCO_NAMED_ATTRIBUTES`): a name prefix is applied to each of them.
pub const NAMED_ATTRIBUTES: &[&str] = &[
    "class",
    "childclass",
    "name",
    "objname",
    "material",
    "texture",
    "joint",
    "joint1",
    "joint2",
    "jointinparent",
    "geom",
    "geom1",
    "geom2",
    "mesh",
    "fixed",
    "actuator",
    "tendon",
    "tendon1",
    "tendon2",
    "slidesite",
    "cranksite",
    "body",
    "body1",
    "body2",
    "hfield",
    "target",
    "prefix",
    "site",
];

/// Parses MJCF text into a tree.
pub fn parse(text: &str) -> Result<Element, String> {
    Element::parse(text.as_bytes()).map_err(|e| e.to_string())
}

/// Writes a tree as compact XML text.
pub fn write(root: &Element) -> Result<String, String> {
    let mut out = Vec::new();
    let config = EmitterConfig::new()
        .perform_indent(false)
        .write_document_declaration(false);
    root.write_with_config(&mut out, config)
        .map_err(|e| e.to_string())?;
    String::from_utf8(out).map_err(|e| e.to_string())
}

/// Child elements of `el`, in order.
pub fn elements(el: &Element) -> impl Iterator<Item = &Element> {
    el.children.iter().filter_map(XMLNode::as_element)
}

/// Mutable child elements of `el`, in order.
pub fn elements_mut(el: &mut Element) -> impl Iterator<Item = &mut Element> {
    el.children.iter_mut().filter_map(XMLNode::as_mut_element)
}

/// The first child named `tag`, appended empty when there is none (robosuite's
/// `create_default_element`).
pub fn child_or_insert<'e>(root: &'e mut Element, tag: &str) -> &'e mut Element {
    let at = root
        .children
        .iter()
        .position(|n| n.as_element().is_some_and(|e| e.name == tag));
    let at = match at {
        Some(i) => i,
        None => {
            root.children.push(XMLNode::Element(Element::new(tag)));
            root.children.len() - 1
        }
    };
    match &mut root.children[at] {
        XMLNode::Element(e) => e,
        // The index points at an element by construction.
        _ => unreachable!("child_or_insert: not an element"),
    }
}

/// Calls `f` on `el` and every element below it, depth first, parents before children.
pub fn walk_mut(el: &mut Element, f: &mut impl FnMut(&mut Element)) {
    f(el);
    for child in elements_mut(el) {
        walk_mut(child, f);
    }
}

/// Calls `f` on `el` and every element below it, depth first, parents before children.
pub fn walk<'e>(el: &'e Element, f: &mut impl FnMut(&'e Element)) {
    f(el);
    for child in elements(el) {
        walk(child, f);
    }
}

/// The first element (depth first, `el` included) with this tag and `name` attribute.
pub fn find_named<'e>(el: &'e Element, tag: &str, name: &str) -> Option<&'e Element> {
    if el.name == tag && el.attributes.get("name").map(String::as_str) == Some(name) {
        return Some(el);
    }
    elements(el).find_map(|c| find_named(c, tag, name))
}

/// Mutable [`find_named`].
pub fn find_named_mut<'e>(el: &'e mut Element, tag: &str, name: &str) -> Option<&'e mut Element> {
    if el.name == tag && el.attributes.get("name").map(String::as_str) == Some(name) {
        return Some(el);
    }
    elements_mut(el).find_map(|c| find_named_mut(c, tag, name))
}

/// Sets an attribute.
pub fn set(el: &mut Element, key: &str, value: impl Into<String>) {
    el.attributes.insert(key.to_string(), value.into());
}

/// Sets an attribute only when it is absent.
pub fn set_default(el: &mut Element, key: &str, value: impl Into<String>) {
    if !el.attributes.contains_key(key) {
        set(el, key, value);
    }
}

/// An attribute's value.
pub fn attr<'e>(el: &'e Element, key: &str) -> Option<&'e str> {
    el.attributes.get(key).map(String::as_str)
}

/// Numbers as robosuite writes them: space separated, shortest round-trip form.
pub fn numbers(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Parses a space-separated number list.
pub fn parse_numbers(text: &str) -> Result<Vec<f64>, String> {
    text.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("`{t}` is not a number"))
        })
        .collect()
}

/// Inlines `<default>` classes the way robosuite's `MujocoXML` does, and removes the
/// `<default>` element. Each direct child of `<default>` that has a `class` is a class; an
/// element with `class="c"` takes the attributes it lacks from the class's child of its own
/// tag, and loses its `class`. Defaults without a class are dropped, as robosuite drops them.
pub fn inline_defaults(root: &mut Element) -> Result<(), String> {
    let Some(at) = root
        .children
        .iter()
        .position(|n| n.as_element().is_some_and(|e| e.name == "default"))
    else {
        return Ok(());
    };
    let default = root.children.remove(at);
    let mut classes: Vec<(String, Element)> = Vec::new();
    if let XMLNode::Element(d) = default {
        for class in elements(&d) {
            if let Some(name) = attr(class, "class") {
                classes.push((name.to_string(), class.clone()));
            }
        }
    }
    let mut missing = None;
    walk_mut(root, &mut |el| {
        let Some(class) = el.attributes.shift_remove("class") else {
            return;
        };
        let Some((_, def)) = classes.iter().find(|(n, _)| *n == class) else {
            missing.get_or_insert(class);
            return;
        };
        if let Some(proto) = elements(def).find(|c| c.name == el.name) {
            for (k, v) in &proto.attributes {
                set_default(el, k, v.clone());
            }
        }
    });
    match missing {
        Some(class) => Err(format!(
            "class `{class}` is used but not defined in <default>"
        )),
        None => Ok(()),
    }
}

/// Makes each `file` attribute of the `<asset>` children absolute, relative to `folder`.
pub fn resolve_asset_files(root: &mut Element, folder: &Path) {
    let asset = child_or_insert(root, "asset");
    for node in elements_mut(asset) {
        if let Some(file) = node.attributes.get_mut("file") {
            let path = folder.join(&*file);
            *file = path.to_string_lossy().into_owned();
        }
    }
}

/// Prefixes every named attribute below `el` with `prefix`, unless it already starts with it
/// (robosuite's `add_prefix`).
pub fn add_prefix(el: &mut Element, prefix: &str) {
    walk_mut(el, &mut |e| {
        for key in NAMED_ATTRIBUTES {
            if let Some(v) = e.attributes.get_mut(*key)
                && !v.starts_with(prefix)
            {
                *v = format!("{prefix}{v}");
            }
        }
    });
}

/// Whether a geom is a collision geom by robosuite's rule: group absent or 0.
pub fn is_collision_geom(el: &Element) -> bool {
    el.name == "geom" && matches!(attr(el, "group"), None | Some("0"))
}

/// Colours every collision geom below `el` (but those `keep` names) and drops its material
/// (robosuite's `recolor_collision_geoms`).
pub fn recolor_collision_geoms(el: &mut Element, rgba: &[f64; 4], keep: Option<&str>) {
    let rgba = numbers(rgba);
    walk_mut(el, &mut |e| {
        if is_collision_geom(e) && (keep.is_none() || attr(e, "name") != keep) {
            set(e, "rgba", rgba.clone());
            e.attributes.shift_remove("material");
        }
    });
}

/// Names the unnamed geoms below `el` `g{n}_col` / `g{n}_vis` by group, counting each group
/// separately in depth-first order (robosuite's robot and gripper models).
pub fn name_geoms_by_group(el: &mut Element) {
    let (mut col, mut vis) = (0usize, 0usize);
    walk_mut(el, &mut |e| {
        if e.name != "geom" || e.attributes.contains_key("name") {
            return;
        }
        match attr(e, "group") {
            None | Some("0") => {
                set(e, "name", format!("g{col}_col"));
                col += 1;
            }
            Some("1") => {
                set(e, "name", format!("g{vis}_vis"));
                vis += 1;
            }
            _ => {}
        }
    });
}

/// The degrees-of-freedom joints below `el` in depth-first order: `<joint>` elements that are
/// not references (no `joint`/`joint1` attribute).
pub fn dof_joints_mut(el: &mut Element) -> Vec<&mut Element> {
    fn go<'e>(el: &'e mut Element, out: &mut Vec<&'e mut Element>) {
        if el.name == "joint"
            && !el.attributes.contains_key("joint")
            && !el.attributes.contains_key("joint1")
        {
            out.push(el);
            return;
        }
        for c in elements_mut(el) {
            go(c, out);
        }
    }
    let mut out = Vec::new();
    go(el, &mut out);
    out
}

/// Appends `other`'s `<asset>` children to `root`'s, skipping those whose tag and name are
/// already there (robosuite's `merge_assets`).
pub fn merge_assets(root: &mut Element, other_asset: &Element) {
    let asset = child_or_insert(root, "asset");
    for a in elements(other_asset) {
        let dup = elements(asset).any(|b| b.name == a.name && attr(b, "name") == attr(a, "name"));
        if !dup {
            asset.children.push(XMLNode::Element(a.clone()));
        }
    }
}

/// Appends the children of `other`'s section `tag` to `root`'s section `tag`.
pub fn append_section(root: &mut Element, other: &Element, tag: &str) {
    let Some(src) = elements(other).find(|e| e.name == tag) else {
        return;
    };
    let items: Vec<XMLNode> = elements(src).cloned().map(XMLNode::Element).collect();
    child_or_insert(root, tag).children.extend(items);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_inline_and_unknown_class_is_an_error() {
        let mut t = parse(
            r#"<mujoco><default><default class="a"><geom rgba="1 0 0 1" type="box"/></default>
            <geom friction="9"/></default><worldbody><geom class="a" type="sphere"/></worldbody></mujoco>"#,
        )
        .unwrap();
        inline_defaults(&mut t).unwrap();
        let xml = write(&t).unwrap();
        assert!(!xml.contains("<default"), "{xml}");
        assert!(
            xml.contains(r#"type="sphere""#) && xml.contains(r#"rgba="1 0 0 1""#),
            "{xml}"
        );
        assert!(!xml.contains("friction"), "{xml}");
        let mut bad =
            parse(r#"<mujoco><default/><worldbody><geom class="x"/></worldbody></mujoco>"#)
                .unwrap();
        assert!(inline_defaults(&mut bad).unwrap_err().contains("`x`"));
    }

    #[test]
    fn prefix_skips_prefixed_and_geoms_are_named_per_group() {
        let mut t =
            parse(r#"<b><geom/><geom group="1"/><geom group="0"/><geom name="p_x" mesh="m"/></b>"#)
                .unwrap();
        name_geoms_by_group(&mut t);
        add_prefix(&mut t, "p_");
        let xml = write(&t).unwrap();
        for want in [
            "p_g0_col",
            "p_g0_vis",
            "p_g1_col",
            r#"name="p_x""#,
            r#"mesh="p_m""#,
        ] {
            assert!(xml.contains(want), "{want} in {xml}");
        }
        assert!(!xml.contains("p_p_"));
    }

    #[test]
    fn assets_merge_once_by_tag_and_name() {
        let mut a = parse(r#"<mujoco><asset><mesh name="m"/></asset></mujoco>"#).unwrap();
        let b =
            parse(r#"<asset><mesh name="m"/><texture name="m"/><mesh name="n"/></asset>"#).unwrap();
        merge_assets(&mut a, &b);
        assert_eq!(elements(child_or_insert(&mut a, "asset")).count(), 3);
    }
}
