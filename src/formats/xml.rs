//! Small helpers over `roxmltree`: element paths for error messages and typed child access.

use roxmltree::{Document, Node};

use super::error::{FormatError, Location};

/// `document/chunks/chunk[1]/cameras/camera[3]`: the element's path, with a 1-based index
/// where siblings share the name.
pub fn path(node: Node<'_, '_>) -> String {
    let mut parts = Vec::new();
    let mut n = Some(node);
    while let Some(e) = n {
        if e.is_element() {
            let name = e.tag_name().name();
            let same: Vec<_> = e
                .parent()
                .map(|p| {
                    p.children()
                        .filter(|c| c.is_element() && c.tag_name().name() == name)
                        .collect()
                })
                .unwrap_or_default();
            if same.len() > 1 {
                let k = same.iter().position(|c| *c == e).unwrap_or(0) + 1;
                parts.push(format!("{name}[{k}]"));
            } else {
                parts.push(name.to_string());
            }
        }
        n = e.parent();
    }
    parts.reverse();
    parts.join("/")
}

/// An error at `node`: its path and its line and column.
pub fn error(
    file: &str,
    doc: &Document<'_>,
    node: Node<'_, '_>,
    message: impl Into<String>,
) -> FormatError {
    let pos = doc.text_pos_at(node.range().start);
    FormatError::Parse {
        file: file.into(),
        location: Location::Xml {
            path: path(node),
            line: pos.row,
            column: pos.col,
        },
        message: message.into(),
    }
}

/// Parses XML text, or names the line and column where it breaks.
pub fn parse<'a>(file: &str, text: &'a str) -> Result<Document<'a>, FormatError> {
    Document::parse(text).map_err(|e| {
        let pos = e.pos();
        FormatError::text(
            file,
            pos.row as usize,
            pos.col as usize,
            format!("expected well-formed XML: {e}"),
        )
    })
}

/// The first child element named `name`.
pub fn child<'a, 'i>(node: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

/// All child elements named `name`.
pub fn children<'a, 'i>(node: Node<'a, 'i>, name: &str) -> impl Iterator<Item = Node<'a, 'i>> {
    node.children()
        .filter(move |c| c.is_element() && c.tag_name().name() == name)
}

/// The child element named `name`, or an error saying it was expected.
pub fn required<'a, 'i>(
    file: &str,
    doc: &Document<'_>,
    node: Node<'a, 'i>,
    name: &str,
) -> Result<Node<'a, 'i>, FormatError> {
    child(node, name).ok_or_else(|| error(file, doc, node, format!("expected a <{name}> element")))
}

/// A numeric attribute, `None` where absent.
pub fn attr_f64(
    file: &str,
    doc: &Document<'_>,
    node: Node<'_, '_>,
    name: &str,
) -> Result<Option<f64>, FormatError> {
    node.attribute(name)
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    error(
                        file,
                        doc,
                        node,
                        format!("attribute {name}: expected a number, found {v:?}"),
                    )
                })
        })
        .transpose()
}

/// A required string attribute.
pub fn attr<'a>(
    file: &str,
    doc: &Document<'_>,
    node: Node<'a, '_>,
    name: &str,
) -> Result<&'a str, FormatError> {
    node.attribute(name)
        .ok_or_else(|| error(file, doc, node, format!("expected attribute {name}")))
}

/// The element's text as whitespace-separated numbers, exactly `n` of them.
pub fn numbers(
    file: &str,
    doc: &Document<'_>,
    node: Node<'_, '_>,
    n: usize,
) -> Result<Vec<f64>, FormatError> {
    let text = node.text().unwrap_or("");
    let v: Option<Vec<f64>> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect();
    match v {
        Some(v) if v.len() == n => Ok(v),
        _ => Err(error(
            file,
            doc,
            node,
            format!("expected {n} numbers, found {:?}", text.trim()),
        )),
    }
}

/// A child element's text as one number, `None` where the child is absent.
pub fn child_f64(
    file: &str,
    doc: &Document<'_>,
    node: Node<'_, '_>,
    name: &str,
) -> Result<Option<f64>, FormatError> {
    child(node, name)
        .map(|c| numbers(file, doc, c, 1).map(|v| v[0]))
        .transpose()
}
