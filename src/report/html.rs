//! The pieces of a campaign's web page (`report/index.html`): escaping, Markdown tables,
//! heat-map tables, and the page itself with its style sheet and its inline self-check.
//!
//! The page is plain HTML and CSS and works from the file system (no server, no network).
//! Its one script is inline and small: with `#selftest` in the URL it checks that every
//! section is there, that every image and video loaded and that nothing raised an error, and
//! writes the result into `<pre id="selftest">` (`SELFTEST {json} END`), which a headless
//! browser's `--dump-dom` shows.
//!
//! Pure: strings in, strings out.

use std::fmt::Write as _;

/// Marks a page this module wrote; a file without it is never overwritten.
pub const GENERATOR: &str = "safecast report";

/// `s` with `&`, `<`, `>`, `"` and `'` escaped.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Inline Markdown of one line: `code`, **bold**, the rest escaped.
fn inline(s: &str) -> String {
    let mut out = String::new();
    for (k, part) in s.split('`').enumerate() {
        if k % 2 == 1 {
            let _ = write!(out, "<code>{}</code>", escape(part));
            continue;
        }
        for (j, bit) in part.split("**").enumerate() {
            if j % 2 == 1 {
                let _ = write!(out, "<strong>{}</strong>", escape(bit));
            } else {
                out.push_str(&escape(bit));
            }
        }
    }
    out
}

fn cells(line: &str) -> Vec<&str> {
    let t = line.trim();
    let t = t.strip_prefix('|').unwrap_or(t);
    let t = t.strip_suffix('|').unwrap_or(t);
    t.split('|').map(str::trim).collect()
}

fn is_separator(line: &str) -> bool {
    let c = cells(line);
    !c.is_empty()
        && c.iter()
            .all(|x| !x.is_empty() && x.chars().all(|ch| matches!(ch, '-' | ':' | ' ')))
}

/// The simple Markdown the report files use, as HTML: paragraphs, `#` headings and pipe
/// tables (first row the header). Numeric cells are right-aligned.
pub fn markdown(md: &str) -> String {
    let lines: Vec<&str> = md.lines().collect();
    let mut out = String::new();
    let mut para: Vec<&str> = Vec::new();
    let flush = |para: &mut Vec<&str>, out: &mut String| {
        if !para.is_empty() {
            let _ = writeln!(out, "<p>{}</p>", inline(&para.join(" ")));
            para.clear();
        }
    };
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        let t = line.trim();
        if t.starts_with('|') && lines.get(i + 1).is_some_and(|l| is_separator(l)) {
            flush(&mut para, &mut out);
            out.push_str("<div class=\"scroll\"><table class=\"md\">\n<thead><tr>");
            for c in cells(t) {
                let _ = write!(out, "<th>{}</th>", inline(c));
            }
            out.push_str("</tr></thead>\n<tbody>\n");
            i += 2;
            while i < lines.len() && lines[i].trim().starts_with('|') {
                out.push_str("<tr>");
                for c in cells(lines[i]) {
                    let numeric = c.starts_with(|ch: char| ch.is_ascii_digit() || ch == '-')
                        && c.chars().any(|ch| ch.is_ascii_digit());
                    let class = if numeric { " class=\"num\"" } else { "" };
                    let _ = write!(out, "<td{class}>{}</td>", inline(c));
                }
                out.push_str("</tr>\n");
                i += 1;
            }
            out.push_str("</tbody></table></div>\n");
            continue;
        }
        if let Some(h) = t.strip_prefix('#') {
            flush(&mut para, &mut out);
            let _ = writeln!(out, "<h4>{}</h4>", inline(h.trim_start_matches('#').trim()));
        } else if t.is_empty() {
            flush(&mut para, &mut out);
        } else {
            para.push(t);
        }
        i += 1;
    }
    flush(&mut para, &mut out);
    out
}

/// A cell of a heat map: successes and labelled episodes (plus those neither).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RateCell {
    /// Episodes that succeeded.
    pub success: usize,
    /// Episodes that failed.
    pub failure: usize,
    /// Episodes aborted or stopped (in no rate).
    pub other: usize,
}

impl RateCell {
    /// Success over success and failure.
    pub fn rate(&self) -> Option<f64> {
        let n = self.success + self.failure;
        (n > 0).then(|| self.success as f64 / n as f64)
    }
}

/// The background of a rate: red (0) through yellow to green (1), light enough for black text.
pub fn rate_colour(rate: f64) -> String {
    let hue = (rate.clamp(0.0, 1.0) * 120.0).round();
    format!("hsl({hue}, 70%, 78%)")
}

/// A heat-map table: one row per `rows` entry, one column per `cols` entry, each cell
/// coloured by its success rate with the rate and the counts in it.
pub fn heatmap(
    corner: &str,
    rows: &[String],
    cols: &[String],
    cell: &dyn Fn(usize, usize) -> Option<RateCell>,
) -> String {
    let mut out = String::from("<div class=\"scroll\"><table class=\"heat\">\n<thead><tr>");
    let _ = write!(out, "<th>{}</th>", escape(corner));
    for c in cols {
        let _ = write!(out, "<th>{}</th>", escape(c));
    }
    out.push_str("</tr></thead>\n<tbody>\n");
    for (r, name) in rows.iter().enumerate() {
        let _ = write!(out, "<tr><th>{}</th>", escape(name));
        for c in 0..cols.len() {
            match cell(r, c) {
                Some(x) => {
                    let n = x.success + x.failure;
                    let (style, text) = match x.rate() {
                        Some(rate) => (
                            format!(" style=\"background:{}\"", rate_colour(rate)),
                            format!("{:.0}%", 100.0 * rate),
                        ),
                        None => (String::new(), "–".to_string()),
                    };
                    let other = if x.other > 0 {
                        format!(" +{} n/a", x.other)
                    } else {
                        String::new()
                    };
                    let _ = write!(
                        out,
                        "<td class=\"num\"{style} title=\"{} success, {} failure, {} aborted or stopped\">{text}<small>{}/{n}{other}</small></td>",
                        x.success, x.failure, x.other, x.success
                    );
                }
                None => out.push_str("<td class=\"empty\"></td>"),
            }
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table></div>\n");
    out
}

/// A plain table: a header row and rows of already-escaped HTML cells.
pub fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = String::from("<div class=\"scroll\"><table class=\"md\">\n<thead><tr>");
    for h in header {
        let _ = write!(out, "<th>{}</th>", escape(h));
    }
    out.push_str("</tr></thead>\n<tbody>\n");
    for r in rows {
        out.push_str("<tr>");
        for c in r {
            let numeric = c.starts_with(|ch: char| ch.is_ascii_digit());
            let class = if numeric { " class=\"num\"" } else { "" };
            let _ = write!(out, "<td{class}>{c}</td>");
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table></div>\n");
    out
}

/// A two-column table without a header: names (escaped here) and HTML values.
pub fn kv_table(rows: &[(&str, String)]) -> String {
    let mut out = String::from("<table class=\"kv\">\n");
    for (k, v) in rows {
        let _ = writeln!(out, "<tr><th>{}</th><td>{v}</td></tr>", escape(k));
    }
    out.push_str("</table>\n");
    out
}

/// One section of the page.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Its element id (the self-check looks for it).
    pub id: &'static str,
    /// Its heading.
    pub title: String,
    /// Its body, HTML.
    pub body: String,
}

const STYLE: &str = r#"
:root { --ink: #1d232b; --muted: #5b6570; --rule: #d8dde3; --bg: #fff; --note: #fff6df; --bad: #fde8e8; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", "DejaVu Sans", sans-serif; color: var(--ink); background: var(--bg); }
header { padding: 18px 28px 10px; border-bottom: 1px solid var(--rule); }
header h1 { margin: 0 0 4px; font-size: 22px; }
header p { margin: 0; color: var(--muted); }
nav { position: sticky; top: 0; background: #f5f7f9; border-bottom: 1px solid var(--rule); padding: 6px 28px; font-size: 14px; z-index: 1; }
nav a { margin-right: 16px; color: #24588f; text-decoration: none; }
main { padding: 0 28px 40px; max-width: 1500px; }
section { margin-top: 26px; }
h2 { font-size: 19px; border-bottom: 2px solid var(--rule); padding-bottom: 3px; }
h3 { font-size: 16px; margin: 18px 0 6px; }
h4 { font-size: 15px; margin: 12px 0 4px; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; margin: 6px 0 12px; font-size: 13.5px; }
th, td { border: 1px solid var(--rule); padding: 3px 8px; text-align: left; vertical-align: top; }
thead th { background: #eef1f4; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
table.heat td { min-width: 74px; text-align: center; }
table.heat td small { display: block; color: #333; font-size: 11px; }
table.heat td.empty { background: #f7f7f7; }
pre { background: #f5f7f9; border: 1px solid var(--rule); padding: 8px; overflow-x: auto; font-size: 12.5px; }
code { font-size: 90%; background: #f1f3f5; padding: 0 3px; border-radius: 3px; }
.notes { background: var(--note); border: 1px solid #e8d9a8; padding: 8px 14px; margin-top: 18px; }
.notes li { margin: 2px 0; }
.bad { background: var(--bad); border: 1px solid #efb4b4; padding: 2px 6px; display: inline-block; }
.ok { color: #1f6f35; }
.cols { display: flex; flex-wrap: wrap; gap: 8px 28px; align-items: flex-start; }
.cols > div { min-width: 0; max-width: 100%; }
.figs { display: flex; flex-wrap: wrap; gap: 16px; }
.figs figure { margin: 0; flex: 1 1 460px; max-width: 600px; }
.figs img { width: 100%; height: auto; border: 1px solid var(--rule); }
figcaption { font-size: 13px; color: var(--muted); }
.kinds { display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 14px; }
.kinds > div > h4 { margin-top: 4px; }
@media (max-width: 900px) { .kinds { grid-template-columns: 1fr; } }
.card { margin: 0 0 12px; border: 1px solid var(--rule); border-radius: 6px; padding: 8px; break-inside: avoid; }
.card img { width: 100%; max-width: 512px; height: auto; display: block; background: #eee; }
.card figcaption { overflow-wrap: anywhere; margin-top: 4px; }
table.kv th { background: #f5f7f9; font-weight: 600; }
.card .meta { font-size: 12.5px; color: var(--muted); margin-top: 4px; }
.card .cmd { font-size: 11.5px; word-break: break-all; }
.tag { font-size: 12px; font-weight: 600; padding: 1px 6px; border-radius: 3px; }
.tag.caught { background: #d9f0df; } .tag.missed { background: #fde2c8; } .tag.false_alarm { background: #fde8e8; }
.legend span { display: inline-block; width: 14px; height: 4px; vertical-align: middle; margin: 0 4px 0 10px; }
details { margin: 6px 0; }
summary { cursor: pointer; color: #24588f; }
#selftest { white-space: pre-wrap; }
@media print {
  nav { display: none; }
  body { font-size: 11pt; }
  main { padding: 0; max-width: none; }
  section { break-inside: auto; }
  table.heat td, .tag, .notes, .bad { -webkit-print-color-adjust: exact; print-color-adjust: exact; }
  details > *:not(summary) { display: block; }
  a { color: inherit; text-decoration: none; }
}
"#;

const SELFTEST: &str = r#"
(function () {
  var errors = [];
  window.addEventListener('error', function (e) {
    var t = e.target;
    errors.push(t && t !== window && (t.src || t.href) ? 'failed to load ' + (t.src || t.href) : String(e.message));
  }, true);
  var ce = console.error;
  console.error = function () { errors.push(Array.prototype.join.call(arguments, ' ')); ce.apply(console, arguments); };
  function check() {
    var want = document.body.getAttribute('data-sections').split(' ');
    var missing = want.filter(function (id) { return !document.getElementById(id); });
    var imgs = Array.prototype.slice.call(document.images), bad = [];
    imgs.forEach(function (i) { if (!(i.complete && i.naturalWidth > 0)) bad.push(i.getAttribute('src')); });
    var vids = Array.prototype.slice.call(document.querySelectorAll('video'));
    vids.forEach(function (v) { if (v.readyState < 2) bad.push(v.currentSrc || v.getAttribute('src')); });
    var r = { sections: want.length, missing_sections: missing, images: imgs.length, videos: vids.length, not_loaded: bad, errors: errors };
    var el = document.getElementById('selftest');
    el.textContent = 'SELF' + 'TEST ' + JSON.stringify(r) + ' E' + 'ND';
    el.hidden = false;
  }
  if (location.hash === '#selftest') {
    if (document.readyState === 'complete') check(); else window.addEventListener('load', check);
  }
})();
"#;

/// The whole page: a header, the notes on what is missing (if any), a navigation bar and the
/// sections, with the style sheet and the self-check inline.
pub fn page(title: &str, subtitle: &str, notes: &[String], sections: &[Section]) -> String {
    let ids: Vec<&str> = sections.iter().map(|s| s.id).collect();
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"{GENERATOR}\">\n<title>{}</title>\n<style>{STYLE}</style>\n<script>{SELFTEST}</script>\n</head>\n\
         <body data-sections=\"{}\">\n<header><h1>{}</h1><p>{}</p></header>\n<nav>",
        escape(title),
        ids.join(" "),
        escape(title),
        escape(subtitle)
    );
    for s in sections {
        let _ = write!(out, "<a href=\"#{}\">{}</a>", s.id, escape(&s.title));
    }
    out.push_str("</nav>\n<main>\n");
    if !notes.is_empty() {
        out.push_str(
            "<div class=\"notes\" id=\"missing\"><strong>Missing from this page:</strong><ul>\n",
        );
        for n in notes {
            let _ = writeln!(out, "<li>{}</li>", escape(n));
        }
        out.push_str("</ul></div>\n");
    }
    for s in sections {
        let _ = write!(
            out,
            "<section id=\"{}\">\n<h2>{}</h2>\n{}\n</section>\n",
            s.id,
            escape(&s.title),
            s.body
        );
    }
    let _ = write!(
        out,
        "<pre id=\"selftest\" hidden></pre>\n</main>\n</body>\n</html>\n"
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_tables_become_html_tables() {
        let md = "Averaged over `α` and **3** seeds.\n\n| Method | F1 |\n|---|---|\n| C1 | 0.5 ± 0.1 |\n| <x> | - |\n";
        let h = markdown(md);
        assert!(
            h.contains("<p>Averaged over <code>α</code> and <strong>3</strong> seeds.</p>"),
            "{h}"
        );
        assert!(h.contains("<th>Method</th><th>F1</th>"), "{h}");
        assert!(
            h.contains("<td>C1</td><td class=\"num\">0.5 ± 0.1</td>"),
            "{h}"
        );
        assert!(
            h.contains("&lt;x&gt;") && !h.contains("<x>"),
            "escaped: {h}"
        );
        assert_eq!(h.matches("<tr>").count(), 3);
    }

    #[test]
    fn heatmap_cells_carry_rate_colour_and_counts() {
        let rows = vec!["camera".to_string()];
        let cols = vec!["L1".to_string(), "L2".to_string()];
        let h = heatmap("family", &rows, &cols, &|_, c| {
            (c == 0).then_some(RateCell {
                success: 3,
                failure: 1,
                other: 1,
            })
        });
        assert!(h.contains(&rate_colour(0.75)), "{h}");
        assert!(h.contains("75%<small>3/4 +1 n/a</small>"), "{h}");
        assert!(h.contains("<td class=\"empty\"></td>"));
        assert_eq!(rate_colour(0.0), "hsl(0, 70%, 78%)");
        assert_eq!(rate_colour(1.0), "hsl(120, 70%, 78%)");
    }

    #[test]
    fn the_page_lists_its_sections_for_the_self_check() {
        let s = |id| Section {
            id,
            title: format!("T {id}"),
            body: String::new(),
        };
        let p = page(
            "A & B",
            "sub",
            &["no detector".into()],
            &[s("run"), s("gallery")],
        );
        assert!(p.contains("data-sections=\"run gallery\""));
        assert!(p.contains("<section id=\"gallery\">"));
        assert!(p.contains("<title>A &amp; B</title>"));
        assert!(p.contains("<li>no detector</li>"));
        assert!(p.contains(GENERATOR));
        assert!(
            !p.contains("http://") && !p.contains("https://"),
            "nothing from the network"
        );
    }
}
