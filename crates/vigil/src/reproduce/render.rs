//! A table as the report holds it, and the report's two renderings: Markdown and a
//! self-contained HTML page.

use serde::Serialize;
use std::fmt::Write as _;

/// A table as both writers render it.
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    pub id: String,
    pub title: String,
    pub note: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Columns that hold measured times (they differ between machines and runs).
    pub time_columns: Vec<usize>,
}

pub fn markdown(header: &[String], figures: &[(String, String)], tables: &[Table]) -> String {
    let mut md = String::from("# vigil reproduction report\n\n");
    for line in header {
        let _ = writeln!(md, "- {line}");
    }
    md.push_str("\n## Figures\n\n");
    for (title, stem) in figures {
        let _ = writeln!(
            md,
            "### {title}\n\n![{title}](figures/{stem}.png) ([SVG](figures/{stem}.svg))\n"
        );
    }
    for t in tables {
        let _ = writeln!(md, "## {}\n\n{}\n", t.title, t.note);
        let _ = writeln!(md, "| {} |", t.header.join(" | "));
        let _ = writeln!(md, "|{}|", t.header.iter().map(|_| "---").collect::<Vec<_>>().join("|"));
        for row in &t.rows {
            let _ = writeln!(
                md,
                "| {} |",
                row.iter().map(|c| c.replace('|', "\\|")).collect::<Vec<_>>().join(" | ")
            );
        }
        md.push('\n');
    }
    md
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

pub fn html(header: &[String], figures: &[(String, String)], tables: &[Table]) -> String {
    let mut h = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>vigil reproduction report</title>\n<style>\n\
         body{font-family:sans-serif;margin:2em;max-width:110em;color:#222}\n\
         table{border-collapse:collapse;margin:1em 0;font-size:0.85em}\n\
         th,td{border:1px solid #bbb;padding:0.25em 0.5em;text-align:left}\n\
         th{background:#eee}td.holds{background:#d8f0d8}td.not{background:#f5d5d5}\n\
         img{max-width:100%;border:1px solid #ddd}\n</style>\n</head>\n<body>\n\
         <h1>vigil reproduction report</h1>\n<ul>\n",
    );
    for line in header {
        let _ = writeln!(h, "<li>{}</li>", escape(line));
    }
    h.push_str("</ul>\n<h2>Figures</h2>\n");
    for (title, stem) in figures {
        let _ = writeln!(
            h,
            "<figure><img src=\"figures/{stem}.png\" alt=\"{t}\"><figcaption>{t} \
             (<a href=\"figures/{stem}.svg\">SVG</a>)</figcaption></figure>",
            t = escape(title)
        );
    }
    for t in tables {
        let _ = writeln!(
            h,
            "<h2 id=\"{}\">{}</h2>\n<p>{}</p>\n<table id=\"table-{}\">",
            t.id,
            escape(&t.title),
            escape(&t.note),
            t.id
        );
        let _ = writeln!(
            h,
            "<tr>{}</tr>",
            t.header.iter().map(|c| format!("<th>{}</th>", escape(c))).collect::<String>()
        );
        for row in &t.rows {
            h.push_str("<tr>");
            for c in row {
                let class = match c.as_str() {
                    "holds" => " class=\"holds\"",
                    "does not hold" => " class=\"not\"",
                    _ => "",
                };
                let _ = write!(h, "<td{class}>{}</td>", escape(c));
            }
            h.push_str("</tr>\n");
        }
        h.push_str("</table>\n");
    }
    h.push_str("</body>\n</html>\n");
    h
}
