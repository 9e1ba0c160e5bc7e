//! The small HTML and SVG writing every report and page of the project shares: escaping text,
//! embedding JSON data in a page, and the skeleton of a self-contained HTML document (its style
//! and script inline, nothing loaded). Plain string functions, no I/O.

/// Escapes text for XML, HTML and SVG, in element content and in double-quoted attributes.
pub fn esc(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JSON text made safe inside a `<script>` element: `<`, `>` and `&` written as JSON escapes, so
/// no string in the data can close the element (`</script>`) or open a comment. The text still
/// parses to the same value.
pub fn json_for_script(json: &str) -> String {
    let mut out = String::with_capacity(json.len());
    for c in json.chars() {
        match c {
            '<' => out.push_str("\\u003c"),
            '>' => out.push_str("\\u003e"),
            '&' => out.push_str("\\u0026"),
            // Valid in JSON, but line terminators in older JavaScript.
            '\u{2028}' => out.push_str("\\u2028"),
            '\u{2029}' => out.push_str("\\u2029"),
            _ => out.push(c),
        }
    }
    out
}

/// A whole HTML document: `<title>` (escaped here), the style sheet inline, then `body` (markup,
/// written by the caller) and, if given, one inline script at the end of the body.
pub fn page(title: &str, style: &str, body: &str, script: Option<&str>) -> String {
    let mut out = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\"/>\n\
         <title>{}</title>\n<style>\n{style}</style>\n</head>\n<body>\n{body}",
        esc(title)
    );
    if let Some(js) = script {
        out.push_str("<script>\n");
        out.push_str(js);
        out.push_str("</script>\n");
    }
    out.push_str("</body>\n</html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_for_content_and_attributes() {
        assert_eq!(esc(r#"a<b & "c">"#), "a&lt;b &amp; &quot;c&quot;&gt;");
        assert_eq!(esc("plain"), "plain");
    }

    #[test]
    fn json_in_a_script_cannot_close_it_and_parses_the_same() {
        let json = serde_json::json!({ "name": "</script><!-- & \u{2028}" }).to_string();
        let safe = json_for_script(&json);
        assert!(!safe.contains('<') && !safe.contains('>') && !safe.contains('&'));
        let back: serde_json::Value = serde_json::from_str(&safe).expect("still JSON");
        assert_eq!(back["name"], "</script><!-- & \u{2028}");
    }

    #[test]
    fn a_page_has_its_title_style_body_and_script_in_order() {
        let p = page("a <b>", "p { }\n", "<p>x</p>\n", Some("let a = 1;\n"));
        assert!(p.starts_with("<!DOCTYPE html>\n<html lang=\"en\">"));
        let at = |s: &str| p.find(s).expect(s);
        assert!(at("<title>a &lt;b&gt;</title>") < at("<style>\np { }\n</style>"));
        assert!(at("</head>") < at("<p>x</p>"));
        assert!(at("<p>x</p>") < at("<script>\nlet a = 1;\n</script>"));
        assert!(p.ends_with("</body>\n</html>\n"));
        assert!(!page("t", "", "", None).contains("<script"));
    }
}
