//! MJCF as text: the few operations composition needs on fragment files (an element's inner
//! text, one element with its nested children). A leaf: no I/O, no other module.

#![warn(missing_docs)]

pub mod tree;

/// Inner text of the first `<tag ...>…</tag>` element (nested same-name tags are matched);
/// `None` when absent or self-closed.
pub fn section(text: &str, tag: &str) -> Option<String> {
    let open = format!("<{tag}");
    let close = format!("</{tag}>");
    let is_open_at = |i: usize| -> Option<usize> {
        // Returns the index just past '>' when an opening tag (not `<tagX`) starts at i.
        let after = i + open.len();
        let next = text[after..].chars().next()?;
        if next == '>' || next.is_whitespace() || next == '/' {
            let gt = after + text[after..].find('>')?;
            Some(gt + 1)
        } else {
            None
        }
    };
    let mut from = 0;
    let (inner_start, self_closed) = loop {
        let start = from + text[from..].find(&open)?;
        if let Some(end) = is_open_at(start) {
            break (end, text[..end - 1].ends_with('/'));
        }
        from = start + open.len();
    };
    if self_closed {
        return None;
    }
    let mut depth = 1usize;
    let mut cursor = inner_start;
    loop {
        let next_close = cursor + text[cursor..].find(&close)?;
        let mut scan = cursor;
        while let Some(rel) = text[scan..next_close].find(&open) {
            let at = scan + rel;
            if let Some(end) = is_open_at(at) {
                if !text[..end - 1].ends_with('/') {
                    depth += 1;
                }
                scan = end;
            } else {
                scan = at + open.len();
            }
        }
        depth -= 1;
        if depth == 0 {
            return Some(text[inner_start..next_close].to_string());
        }
        cursor = next_close + close.len();
    }
}

/// The whole first `<tag ...>…</tag>` (or self-closed `<tag .../>`) element starting at or
/// after byte `from` whose opening tag contains `needle` (e.g. `name="panda_hand"`), nested
/// same-name tags included.
pub fn element<'t>(text: &'t str, tag: &str, needle: &str, from: usize) -> Option<&'t str> {
    let open = format!("<{tag}");
    let close = format!("</{tag}>");
    let mut at = from;
    let start = loop {
        let i = at + text.get(at..)?.find(&open)?;
        let gt = i + text[i..].find('>')?;
        let head = &text[i..=gt];
        let boundary = text[i + open.len()..].chars().next();
        if head.contains(needle)
            && boundary.is_some_and(|c| c.is_whitespace() || c == '>' || c == '/')
        {
            break i;
        }
        at = i + open.len();
    };
    let head_end = start + text[start..].find('>')? + 1;
    if text[..head_end].ends_with("/>") {
        return Some(&text[start..head_end]);
    }
    let mut depth = 1usize;
    let mut cursor = head_end;
    while depth > 0 {
        let next_open = text[cursor..].find(&open).map(|i| cursor + i);
        let next_close = cursor + text[cursor..].find(&close)?;
        match next_open {
            Some(o) if o < next_close => {
                let gt = o + text[o..].find('>')?;
                if !text[..=gt].ends_with("/>") {
                    depth += 1;
                }
                cursor = gt + 1;
            }
            _ => {
                depth -= 1;
                cursor = next_close + close.len();
            }
        }
    }
    Some(&text[start..cursor])
}

/// `head` (an opening tag) with attribute `attr` set to `value`, added when absent.
pub fn set_attr(head: &str, attr: &str, value: &str) -> String {
    let key = format!(" {attr}=\"");
    if let Some(i) = head.find(&key) {
        let v0 = i + key.len();
        if let Some(len) = head[v0..].find('"') {
            return format!("{}{}{}", &head[..v0], value, &head[v0 + len..]);
        }
    }
    let end = if head.ends_with("/>") {
        head.len() - 2
    } else {
        head.len() - 1
    };
    format!("{} {attr}=\"{value}\"{}", &head[..end], &head[end..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn section_finds_inner_text() {
        let xml =
            "<mujoco><asset><material name=\"m\"/></asset><worldbody><body/></worldbody></mujoco>";
        assert_eq!(
            section(xml, "asset").as_deref(),
            Some("<material name=\"m\"/>")
        );
        assert_eq!(section(xml, "worldbody").as_deref(), Some("<body/>"));
        assert_eq!(section(xml, "actuator"), None);
    }

    #[test]
    fn section_matches_nested_tags() {
        let xml = "<default><geom a=\"1\"/><default class=\"pad\"><geom/></default><default class=\"x\"/></default><x/>";
        assert_eq!(
            section(xml, "default").as_deref(),
            Some("<geom a=\"1\"/><default class=\"pad\"><geom/></default><default class=\"x\"/>")
        );
    }

    #[test]
    fn section_ignores_longer_tag_names() {
        let xml = "<assets>x</assets><asset>y</asset>";
        assert_eq!(section(xml, "asset").as_deref(), Some("y"));
    }

    #[test]
    fn element_returns_a_nested_subtree() {
        let xml = "<body name=\"a\"><body name=\"hand\" pos=\"1\"><body name=\"f\"/><body name=\"g\"><geom/></body></body><body/></body>";
        assert_eq!(
            element(xml, "body", "name=\"hand\"", 0),
            Some(
                "<body name=\"hand\" pos=\"1\"><body name=\"f\"/><body name=\"g\"><geom/></body></body>"
            )
        );
        assert_eq!(
            element(xml, "body", "name=\"f\"", 0),
            Some("<body name=\"f\"/>")
        );
        assert_eq!(element(xml, "body", "name=\"zz\"", 0), None);
    }

    #[test]
    fn set_attr_replaces_or_adds() {
        assert_eq!(
            set_attr("<body pos=\"1 2 3\">", "pos", "0 0 0"),
            "<body pos=\"0 0 0\">"
        );
        assert_eq!(
            set_attr("<body pos=\"1\">", "quat", "1 0 0 0"),
            "<body pos=\"1\" quat=\"1 0 0 0\">"
        );
        assert_eq!(set_attr("<site/>", "size", "1"), "<site size=\"1\"/>");
    }
}
