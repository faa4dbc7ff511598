//! S-expression reader for the BDDL dialect, with 1-based line/column positions.
//!
//! Two dialect quirks are handled here: `;` starts a comment to the end of the line, and the
//! body of `(:language ...)` is free text up to the closing paren (kept as one [`Sexpr::Text`]).

use super::{ErrorKind, Pos};

/// Deepest nesting of parentheses a file may have. LIBERO's files nest 6 deep; the bound keeps
/// every later walk over the tree (the predicate builder, goal evaluation, the writer, even
/// dropping the tree) far from the stack limit, whatever the input.
pub const MAX_DEPTH: usize = 64;

/// One node of the tree.
#[derive(Debug, Clone, PartialEq)]
pub enum Sexpr {
    /// A bare word: a name, a keyword such as `:init`, or a number.
    Atom { text: String, pos: Pos },
    /// The free text of a `:language` section (whitespace collapsed).
    Text { text: String, pos: Pos },
    /// A parenthesised list; `pos` is the opening paren, `close` the closing one.
    List {
        items: Vec<Sexpr>,
        pos: Pos,
        close: Pos,
    },
}

impl Sexpr {
    /// Position of the node's first character.
    pub fn pos(&self) -> Pos {
        match self {
            Sexpr::Atom { pos, .. } | Sexpr::Text { pos, .. } | Sexpr::List { pos, .. } => *pos,
        }
    }

    /// The word of an atom (not of free text).
    pub fn atom(&self) -> Option<&str> {
        match self {
            Sexpr::Atom { text, .. } => Some(text),
            _ => None,
        }
    }

    /// The items of a list.
    pub fn list(&self) -> Option<&[Sexpr]> {
        match self {
            Sexpr::List { items, .. } => Some(items),
            _ => None,
        }
    }

    /// Short description used in error messages.
    pub fn describe(&self) -> String {
        match self {
            Sexpr::Atom { text, .. } => format!("`{text}`"),
            Sexpr::Text { .. } => "free text".to_string(),
            Sexpr::List { .. } => "a list".to_string(),
        }
    }
}

struct Cursor<'a> {
    chars: std::iter::Peekable<std::str::Chars<'a>>,
    line: usize,
    col: usize,
}

impl Cursor<'_> {
    fn pos(&self) -> Pos {
        Pos {
            line: self.line,
            col: self.col,
        }
    }

    fn peek(&mut self) -> Option<char> {
        self.chars.peek().copied()
    }

    fn bump(&mut self) -> Option<char> {
        let c = self.chars.next()?;
        if c == '\n' {
            self.line += 1;
            self.col = 1;
        } else {
            self.col += 1;
        }
        Some(c)
    }

    /// Skips whitespace and `;` comments.
    fn skip_trivia(&mut self) {
        while let Some(c) = self.peek() {
            if c.is_whitespace() {
                self.bump();
            } else if c == ';' {
                while let Some(c) = self.peek() {
                    if c == '\n' {
                        break;
                    }
                    self.bump();
                }
            } else {
                break;
            }
        }
    }
}

fn is_delim(c: char) -> bool {
    c.is_whitespace() || c == '(' || c == ')' || c == ';'
}

/// Reads every top-level form of `src`.
pub fn read_all(src: &str) -> Result<Vec<Sexpr>, (Pos, ErrorKind)> {
    let mut cur = Cursor {
        chars: src.chars().peekable(),
        line: 1,
        col: 1,
    };
    // Stack of open lists: (items, opening position).
    let mut stack: Vec<(Vec<Sexpr>, Pos)> = Vec::new();
    let mut top: Vec<Sexpr> = Vec::new();
    loop {
        cur.skip_trivia();
        let pos = cur.pos();
        let Some(c) = cur.peek() else { break };
        match c {
            '(' => {
                if stack.len() >= MAX_DEPTH {
                    return Err((pos, ErrorKind::TooDeep { limit: MAX_DEPTH }));
                }
                cur.bump();
                stack.push((Vec::new(), pos));
            }
            ')' => {
                cur.bump();
                let Some((items, open)) = stack.pop() else {
                    return Err((pos, ErrorKind::UnbalancedClose));
                };
                let node = Sexpr::List {
                    items,
                    pos: open,
                    close: pos,
                };
                match stack.last_mut() {
                    Some((parent, _)) => parent.push(node),
                    None => top.push(node),
                }
            }
            _ => {
                let mut text = String::new();
                while let Some(c) = cur.peek() {
                    if is_delim(c) {
                        break;
                    }
                    text.push(c);
                    cur.bump();
                }
                let first_in_list = stack.last().is_some_and(|(items, _)| items.is_empty());
                let is_language = first_in_list && text.eq_ignore_ascii_case(":language");
                // A section keyword deeper than `(define (:section` means the section before it
                // was never closed; say so here rather than at the end of the file.
                if first_in_list && stack.len() > 2 && super::is_section_keyword(&text) {
                    return Err((
                        stack[1].1,
                        ErrorKind::UnclosedBeforeSection {
                            section: text,
                            at: stack.last().map_or(pos, |(_, p)| *p),
                        },
                    ));
                }
                let node = Sexpr::Atom { text, pos };
                let Some((parent, _)) = stack.last_mut() else {
                    return Err((pos, ErrorKind::AtomOutsideList(node.describe())));
                };
                parent.push(node);
                if is_language {
                    cur.skip_trivia();
                    let text_pos = cur.pos();
                    let mut raw = String::new();
                    while let Some(c) = cur.peek() {
                        if c == ')' || c == '(' {
                            break;
                        }
                        raw.push(c);
                        cur.bump();
                    }
                    let words: Vec<&str> = raw.split_whitespace().collect();
                    parent.push(Sexpr::Text {
                        text: words.join(" "),
                        pos: text_pos,
                    });
                }
            }
        }
    }
    if let Some((_, open)) = stack.pop() {
        // Report the innermost list that is still open at the end of the input.
        return Err((open, ErrorKind::UnbalancedOpen));
    }
    Ok(top)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_nested_lists_with_positions() {
        let forms = read_all("(a (b c)\n  d)").unwrap();
        assert_eq!(forms.len(), 1);
        let items = forms[0].list().unwrap();
        assert_eq!(items[0].atom(), Some("a"));
        assert_eq!(items[1].pos(), Pos { line: 1, col: 4 });
        assert_eq!(items[2].pos(), Pos { line: 2, col: 3 });
    }

    #[test]
    fn language_is_free_text() {
        let forms = read_all("(x (:language Pick  the bowl,\n now) y)").unwrap();
        let lang = forms[0].list().unwrap()[1].list().unwrap();
        assert_eq!(
            lang[1],
            Sexpr::Text {
                text: "Pick the bowl, now".into(),
                pos: Pos { line: 1, col: 15 }
            }
        );
    }

    #[test]
    fn comments_are_skipped() {
        let forms = read_all("; head\n(a ; note )\n b)").unwrap();
        assert_eq!(forms[0].list().unwrap().len(), 2);
    }

    #[test]
    fn nesting_deeper_than_the_limit_is_an_error_not_a_stack_overflow() {
        let ok = format!("{}{}", "(".repeat(MAX_DEPTH), ")".repeat(MAX_DEPTH));
        assert!(read_all(&ok).is_ok());
        let deep = "(".repeat(1_000_000);
        let (pos, kind) = read_all(&deep).unwrap_err();
        assert_eq!(kind, ErrorKind::TooDeep { limit: MAX_DEPTH });
        assert_eq!(
            pos,
            Pos {
                line: 1,
                col: MAX_DEPTH + 1
            }
        );
    }

    #[test]
    fn unbalanced_parens_report_positions() {
        let (pos, kind) = read_all("(a (b)\n").unwrap_err();
        assert_eq!(kind, ErrorKind::UnbalancedOpen);
        assert_eq!(pos, Pos { line: 1, col: 1 });
        let (pos, kind) = read_all("(define\n (:init (On a b)\n (:goal (x)))").unwrap_err();
        assert_eq!(pos, Pos { line: 2, col: 2 });
        assert!(matches!(kind, ErrorKind::UnclosedBeforeSection { .. }));
        let (pos, kind) = read_all("(a)\n  )").unwrap_err();
        assert_eq!(kind, ErrorKind::UnbalancedClose);
        assert_eq!(pos, Pos { line: 2, col: 3 });
    }
}
