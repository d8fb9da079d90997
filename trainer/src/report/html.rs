//! The report page: plain HTML with inline CSS, readable without JavaScript. Its one inline
//! script only checks, once the page has loaded, that every image decoded, and writes the result
//! into the `#image-check` node and the title (the headless-browser test reads them).

use std::fmt::Write as _;

/// Escapes text for HTML element content and attribute values.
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

fn cells(line: &str) -> Vec<String> {
    let t = line.trim();
    let t = t.strip_prefix('|').unwrap_or(t);
    let t = t.strip_suffix('|').unwrap_or(t);
    t.split('|').map(|c| c.trim().to_string()).collect()
}

fn is_separator(line: &str) -> bool {
    let c = cells(line);
    !c.is_empty() && c.iter().all(|c| !c.is_empty() && c.chars().all(|ch| matches!(ch, '-' | ':' | ' ')))
}

/// Converts Markdown with pipe tables (as `vibe-train score` and `vibe-train eval` print) to HTML:
/// each table becomes a `<table>`, headings `<h4>`, other non-empty lines paragraphs. Everything
/// is escaped; inline Markdown (`**`, backticks) is shown as written.
pub fn markdown_to_html(md: &str) -> String {
    let lines: Vec<&str> = md.lines().collect();
    let mut out = String::new();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        if l.starts_with('|') {
            let start = i;
            while i < lines.len() && lines[i].trim().starts_with('|') {
                i += 1;
            }
            let block = &lines[start..i];
            out.push_str("<table>\n");
            let (head, body) =
                if block.len() >= 2 && is_separator(block[1]) { (Some(block[0]), &block[2..]) } else { (None, block) };
            if let Some(h) = head {
                out.push_str("<thead><tr>");
                for c in cells(h) {
                    let _ = write!(out, "<th>{}</th>", escape(&c));
                }
                out.push_str("</tr></thead>\n");
            }
            out.push_str("<tbody>\n");
            for r in body.iter().filter(|r| !is_separator(r)) {
                out.push_str("<tr>");
                for c in cells(r) {
                    let _ = write!(out, "<td>{}</td>", escape(&c));
                }
                out.push_str("</tr>\n");
            }
            out.push_str("</tbody></table>\n");
            continue;
        }
        if let Some(h) = l.strip_prefix('#') {
            let _ = writeln!(out, "<h4>{}</h4>", escape(h.trim_start_matches('#').trim()));
        } else if !l.is_empty() {
            let _ = writeln!(out, "<p>{}</p>", escape(l));
        }
        i += 1;
    }
    out
}

/// A figure: the image (a file name beside the page), its alternative text, and an explanation
/// (HTML) shown above it.
pub fn figure(src: &str, alt: &str, explanation_html: &str) -> String {
    format!(
        "<figure>\n<figcaption>{explanation_html}</figcaption>\n<img src=\"{}\" alt=\"{}\">\n</figure>\n",
        escape(src),
        escape(alt)
    )
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1500px;margin:1em auto;padding:0 1em;color:#222}\
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}\
pre{background:#f4f4f4;padding:.6em;overflow-x:auto;white-space:pre-wrap}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.2em .5em;text-align:right}\
td:first-child,th:first-child{text-align:left}\
figure{margin:1em 0}figcaption{max-width:60em;margin-bottom:.4em}\
img{max-width:100%;border:1px solid #ddd}.grid{display:flex;flex-wrap:wrap;gap:1em}.grid figure{width:650px}\
.note{color:#8a4b00}#image-check{color:#666;font-size:.9em}";

const CHECK_SCRIPT: &str = r#"<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0, bad = [];
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } else { bad.push(imgs[i].getAttribute('src')); }
  }
  var n = document.getElementById('image-check');
  n.setAttribute('data-status', bad.length ? 'failed' : 'ok');
  n.setAttribute('data-loaded', String(ok));
  n.setAttribute('data-total', String(imgs.length));
  n.textContent = 'Image check: ' + ok + ' of ' + imgs.length + ' images loaded' +
    (bad.length ? '; not loaded: ' + bad.join(', ') : '.');
  document.title = document.title + ' [images ' + ok + '/' + imgs.length + ']';
});
</script>"#;

/// The whole page around the body's sections.
pub fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n\
         {CHECK_SCRIPT}\n</head>\n<body>\n{body}\n<p id=\"image-check\" data-status=\"pending\">Image check: not run \
         (it needs JavaScript; the page reads the same without it).</p>\n</body>\n</html>\n",
        escape(title)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_tables_become_escaped_html_tables() {
        let md = "# Tracking\n\n| seq | MOTA |\n|---|---:|\n| a<b | 0.5 |\n| overall | 0.6 |\nnote & more\n";
        let h = markdown_to_html(md);
        assert!(h.contains("<h4>Tracking</h4>"), "{h}");
        assert!(h.contains("<th>seq</th><th>MOTA</th>"), "{h}");
        assert!(h.contains("<td>a&lt;b</td><td>0.5</td>"), "{h}");
        assert_eq!(h.matches("<tr>").count(), 3, "{h}");
        assert!(h.contains("<p>note &amp; more</p>"), "{h}");
        assert!(!h.contains("---"), "{h}");
    }

    #[test]
    fn the_page_has_the_check_node_and_escapes_its_title() {
        let p = page("a <b>", &figure("x.png", "x", "<p>hi</p>"));
        assert!(p.contains("<title>a &lt;b&gt;</title>"));
        assert!(p.contains("id=\"image-check\""));
        assert!(p.contains("<img src=\"x.png\" alt=\"x\">"));
    }
}
