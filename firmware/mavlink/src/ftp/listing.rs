//! ListDirectory's entry format, shared by the server (encoding) and the client
//! (parsing): `F<name>\t<size>\0` for a file, `D<name>\0` for a directory, `S\0` for an
//! entry the server skipped. Every entry, `S` included, counts one towards the `offset`
//! (entry index) of the next request, as pymavlink's mavftp and MAVSDK count them.

use thiserror::Error;

/// One directory entry on the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DirEntry {
    /// A regular file and its size in bytes.
    File {
        /// The name (one path component).
        name: String,
        /// Size in bytes.
        size: u64,
    },
    /// A directory.
    Directory {
        /// The name (one path component).
        name: String,
    },
    /// An entry the server does not describe (PX4 sends these for special files).
    Skip,
}

/// Why listing data does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ListingError {
    /// An entry is not `F<name>\t<size>`, `D<name>` or `S`.
    #[error("malformed directory entry {0:?}")]
    BadEntry(String),
}

impl DirEntry {
    /// Whether `name` can be sent: one non-empty component without the separators of
    /// the format (NUL, tab) or of paths (`/`).
    pub fn sendable_name(name: &str) -> bool {
        !name.is_empty() && !name.contains(['\0', '\t', '/'])
    }

    /// The entry's bytes, its NUL terminator included.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            DirEntry::File { name, size } => {
                out.push(b'F');
                out.extend_from_slice(name.as_bytes());
                out.push(b'\t');
                out.extend_from_slice(size.to_string().as_bytes());
            }
            DirEntry::Directory { name } => {
                out.push(b'D');
                out.extend_from_slice(name.as_bytes());
            }
            DirEntry::Skip => out.push(b'S'),
        }
        out.push(0);
        out
    }

    /// Parses the data of a ListDirectory ACK.
    pub fn parse_all(data: &[u8]) -> Result<Vec<DirEntry>, ListingError> {
        data.split(|&b| b == 0)
            .filter(|chunk| !chunk.is_empty())
            .map(DirEntry::parse)
            .collect()
    }

    fn parse(chunk: &[u8]) -> Result<DirEntry, ListingError> {
        let bad = || ListingError::BadEntry(String::from_utf8_lossy(chunk).into_owned());
        let text = std::str::from_utf8(chunk).map_err(|_| bad())?;
        let mut chars = text.chars();
        let kind = chars.next().ok_or_else(bad)?;
        let rest = chars.as_str();
        match kind {
            'F' => {
                let (name, size) = rest.split_once('\t').ok_or_else(bad)?;
                let size = size.parse().map_err(|_| bad())?;
                Ok(DirEntry::File {
                    name: name.to_owned(),
                    size,
                })
            }
            'D' => Ok(DirEntry::Directory {
                name: rest.to_owned(),
            }),
            'S' => Ok(DirEntry::Skip),
            _ => Err(bad()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_encode_in_the_spec_format_and_parse_back() {
        let entries = vec![
            DirEntry::File {
                name: "TestFile3.xml".into(),
                size: 223,
            },
            DirEntry::Directory {
                name: "logs".into(),
            },
            DirEntry::Skip,
        ];
        let bytes: Vec<u8> = entries.iter().flat_map(DirEntry::encode).collect();
        assert_eq!(bytes, b"FTestFile3.xml\t223\0Dlogs\0S\0");
        assert_eq!(DirEntry::parse_all(&bytes), Ok(entries));
    }

    #[test]
    fn malformed_entries_are_refused_and_padding_ignored() {
        assert!(DirEntry::parse_all(b"Fnosize\0").is_err());
        assert!(DirEntry::parse_all(b"Xwhat\0").is_err());
        assert!(DirEntry::parse_all(b"F\xff\t1\0").is_err());
        assert_eq!(
            DirEntry::parse_all(b"Da\0\0\0"),
            Ok(vec![DirEntry::Directory { name: "a".into() }])
        );
    }

    #[test]
    fn names_with_format_separators_are_not_sendable() {
        assert!(DirEntry::sendable_name("firmware.bin"));
        assert!(!DirEntry::sendable_name("a\tb"));
        assert!(!DirEntry::sendable_name(""));
        assert!(!DirEntry::sendable_name("a/b"));
    }
}
