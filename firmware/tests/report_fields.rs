//! The README's `HESTIA_RESULT` field list names exactly the keys of `report::Report`,
//! nested keys included, so the two cannot drift apart.

use std::collections::BTreeMap;

use hestia_firmware::report::Report;

/// Each key, with the keys of its value when that is an object (sorted).
type Keys = BTreeMap<String, Vec<String>>;

/// The keys of a serialised report.
fn report_keys() -> Keys {
    let v = serde_json::to_value(Report::default()).expect("serialise");
    let serde_json::Value::Object(top) = v else {
        panic!("the report serialises as an object: {v}");
    };
    top.into_iter()
        .map(|(k, v)| {
            let mut nested: Vec<String> = v
                .as_object()
                .map(|o| o.keys().cloned().collect())
                .unwrap_or_default();
            nested.sort();
            (k, nested)
        })
        .collect()
}

/// The keys of the README's list: the first paragraph of its `HESTIA_RESULT` section.
/// A backticked word is a key, one inside `{...}` a key of the key before the braces,
/// one inside `(...)` a value, not a key.
fn readme_keys() -> Keys {
    let readme = include_str!("../README.md");
    let section = readme
        .split("## `HESTIA_RESULT` fields")
        .nth(1)
        .expect("README has a `HESTIA_RESULT` fields section");
    let list = section
        .trim_start()
        .split("\n\n")
        .next()
        .unwrap_or_default();
    let mut keys = Keys::new();
    let (mut parens, mut braces) = (0usize, 0usize);
    let mut last: Option<String> = None;
    let mut chars = list.chars();
    while let Some(c) = chars.next() {
        match c {
            '(' => parens += 1,
            ')' => parens = parens.saturating_sub(1),
            '{' => braces += 1,
            '}' => braces = braces.saturating_sub(1),
            '`' => {
                let word: String = chars.by_ref().take_while(|&c| c != '`').collect();
                if parens > 0 {
                    continue;
                }
                if braces > 0 {
                    let parent = last.as_ref().expect("nested keys follow a key");
                    keys.get_mut(parent).expect("parent listed").push(word);
                } else {
                    assert!(
                        keys.insert(word.clone(), Vec::new()).is_none(),
                        "{word} listed twice"
                    );
                    last = Some(word);
                }
            }
            _ => {}
        }
    }
    for nested in keys.values_mut() {
        nested.sort();
    }
    keys
}

#[test]
fn the_readme_lists_exactly_the_report_keys() {
    let (readme, report) = (readme_keys(), report_keys());
    let missing: Vec<_> = report.keys().filter(|k| !readme.contains_key(*k)).collect();
    let extra: Vec<_> = readme.keys().filter(|k| !report.contains_key(*k)).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "README `HESTIA_RESULT` fields: missing {missing:?}, not in the report {extra:?}"
    );
    for (k, nested) in &report {
        assert_eq!(
            &readme[k], nested,
            "README `HESTIA_RESULT` fields: the keys of `{k}`"
        );
    }
}
