//! Object File Format (OFF), ASCII. Written here: no maintained crate reads it.
//!
//! Accepted: an optional header keyword `[ST][C][N]OFF` (colours, normals and texture
//! coordinates after the three coordinates are ignored), `#` comments, the counts line on
//! the header line or after it, one vertex per line and polygons `n i0 .. i(n-1)` split as
//! fans. Binary OFF and 4-D / n-D variants are refused with a clear message.

use hestia_core::Vec3;

use super::{MeshError, MeshFormat, TriMesh, checked, fan};

fn err(line: usize, message: impl std::fmt::Display) -> MeshError {
    MeshError::parse(MeshFormat::Off, format!("line {line}: {message}"))
}

/// Whether `token` is an OFF header keyword; `Err` for variants this parser refuses.
fn header_keyword(token: &str) -> Result<bool, String> {
    let Some(prefix) = token.strip_suffix("OFF") else {
        return Ok(false);
    };
    let rest = prefix.strip_prefix("ST").unwrap_or(prefix);
    let rest = rest.strip_prefix('C').unwrap_or(rest);
    let rest = rest.strip_prefix('N').unwrap_or(rest);
    match rest {
        "" => Ok(true),
        "4" | "n" | "4n" => Err(format!("{token}: only 3-D OFF is supported")),
        _ => Err(format!("unknown OFF header {token:?}")),
    }
}

/// Parses OFF text.
pub fn from_str(text: &str) -> Result<TriMesh, MeshError> {
    // Non-empty lines with comments removed, numbered from 1.
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let Some((first_no, first)) = lines.next() else {
        return Err(err(0, "empty file"));
    };
    let mut tokens: Vec<&str> = first.split_whitespace().collect();
    let mut counts_line = first_no;
    match header_keyword(tokens[0]) {
        Ok(true) => {
            tokens.remove(0);
            if tokens.first() == Some(&"BINARY") {
                return Err(err(first_no, "binary OFF is not supported"));
            }
            if tokens.is_empty() {
                let Some((no, l)) = lines.next() else {
                    return Err(err(first_no, "missing the counts line"));
                };
                counts_line = no;
                tokens = l.split_whitespace().collect();
            }
        }
        Ok(false) => {}
        Err(e) => return Err(err(first_no, e)),
    }
    let count = |i: usize, what: &str| -> Result<usize, MeshError> {
        tokens
            .get(i)
            .ok_or_else(|| err(counts_line, format!("missing the {what} count")))?
            .parse::<usize>()
            .map_err(|_| err(counts_line, format!("bad {what} count {:?}", tokens[i])))
    };
    let (nv, nf) = (count(0, "vertex")?, count(1, "face")?);

    let mut vertices = Vec::with_capacity(nv.min(text.len() / 6));
    for _ in 0..nv {
        let Some((no, l)) = lines.next() else {
            return Err(err(
                0,
                format!("file ends after {} of {nv} vertices", vertices.len()),
            ));
        };
        let mut c = [0f32; 3];
        let mut it = l.split_whitespace();
        for v in &mut c {
            let t = it
                .next()
                .ok_or_else(|| err(no, "a vertex needs 3 coordinates"))?;
            *v = t
                .parse()
                .map_err(|_| err(no, format!("bad coordinate {t:?}")))?;
        }
        vertices.push(Vec3::new(c[0], c[1], c[2]));
    }
    let mut raw = Vec::new();
    let mut poly = Vec::new();
    for f in 0..nf {
        let Some((no, l)) = lines.next() else {
            return Err(err(0, format!("file ends after {f} of {nf} faces")));
        };
        let mut it = l.split_whitespace();
        let n: usize = it
            .next()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| err(no, "a face starts with its corner count"))?;
        poly.clear();
        for _ in 0..n {
            let t = it
                .next()
                .ok_or_else(|| err(no, format!("face has fewer than {n} indices")))?;
            poly.push(
                t.parse::<u64>()
                    .map_err(|_| err(no, format!("bad vertex index {t:?}")))?,
            );
        }
        raw.extend(fan(&poly));
    }
    checked(vertices, raw)
}

/// Parses OFF bytes (UTF-8 / ASCII).
pub fn from_bytes(bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| MeshError::parse(MeshFormat::Off, format!("not text: {e}")))?;
    from_str(text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshErrorKind;

    #[test]
    fn header_variants_comments_and_fans() {
        let body =
            "4 2 0\n0 0 0\n1 0 0  # corner\n1 1 0\n0 1 0 255 0 0\n4 0 1 2 3 1 2 3\n3 0 1 2\n";
        for text in [
            format!("OFF\n# a comment\n{body}"),
            format!("COFF\n\n{body}"),
            format!("OFF {body}"),
            body.to_string(),
        ] {
            let m = from_str(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(m.len(), 3, "{text}");
            assert!((m.area() - 1.5).abs() < 1e-6);
        }
    }

    #[test]
    fn malformed_and_empty_are_errors() {
        for bad in [
            "",
            "OFF\n",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n",
            "OFF\nx 1 0\n",
            "4OFF\n1 0 0\n0 0 0 1\n",
            "OFF BINARY\n",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n",
        ] {
            assert!(
                matches!(
                    from_str(bad).unwrap_err().reason,
                    MeshErrorKind::Parse { .. }
                ),
                "{bad:?}"
            );
        }
        assert!(matches!(
            from_str("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
                .unwrap_err()
                .reason,
            MeshErrorKind::IndexOutOfRange { index: 7, .. }
        ));
        assert!(matches!(
            from_str("OFF\n0 0 0\n").unwrap_err().reason,
            MeshErrorKind::NoTriangles
        ));
        assert!(from_bytes(&[0xff, 0xfe, 0x00]).is_err());
    }
}
