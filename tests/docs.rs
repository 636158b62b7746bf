//! The documentation holds together: every relative link of the Markdown files resolves (the file
//! exists, and an anchor names a heading of it), the README's test command is the one CI runs, and the
//! source cites the project's own documents rather than issue numbers or a document it does not ship.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The Markdown files a reader follows links through.
fn markdown_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = ["README.md", "CONTRIBUTING.md", "CHANGELOG.md", "console/README.md"]
        .iter()
        .map(|f| root().join(f))
        .collect();
    files.extend(files_under(&root().join("docs"), "md"));
    files.extend(files_under(&root().join("tests/golden"), "md"));
    files.sort();
    files
}

fn files_under(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.file_name().is_some_and(|n| n == "node_modules") {
            continue;
        }
        if path.is_dir() {
            out.extend(files_under(&path, ext));
        } else if path.extension().is_some_and(|e| e == ext) {
            out.push(path);
        }
    }
    out
}

/// The lines of a Markdown text outside fenced code blocks, with their numbers (1-based).
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut fenced = false;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced {
            out.push((i + 1, line));
        }
    }
    out
}

/// A line with its inline code spans removed (a link inside backticks is not a link).
fn without_code_spans(line: &str) -> String {
    let mut out = String::new();
    let mut in_code = false;
    for c in line.chars() {
        if c == '`' {
            in_code = !in_code;
        } else if !in_code {
            out.push(c);
        }
    }
    out
}

/// The targets of the inline links `[text](target)` and images `![alt](target)` of a line.
fn link_targets(line: &str) -> Vec<String> {
    let line = without_code_spans(line);
    let mut targets = Vec::new();
    let mut rest = line.as_str();
    while let Some(at) = rest.find("](") {
        let after = &rest[at + 2..];
        let Some(end) = after.find(')') else { break };
        // `[text](target "title")`: the target is the first word.
        let target = after[..end].split_whitespace().next().unwrap_or("");
        targets.push(target.trim_matches(['<', '>']).to_string());
        rest = &after[end..];
    }
    targets
}

/// GitHub's anchor of a heading: lower case, letters, digits, `-` and `_` kept, spaces to `-`, the rest
/// dropped; a repeated heading gets `-1`, `-2`, … .
fn anchors(text: &str) -> HashSet<String> {
    let mut seen = HashSet::new();
    for (_, line) in prose_lines(text) {
        let trimmed = line.trim_start();
        if !trimmed.starts_with('#') {
            continue;
        }
        let title = trimmed.trim_start_matches('#');
        if !title.starts_with(' ') {
            continue;
        }
        // A link in a heading contributes its text only.
        let mut plain = String::new();
        let mut chars = title.trim().chars().peekable();
        while let Some(c) = chars.next() {
            if c == ']' && chars.peek() == Some(&'(') {
                for c in chars.by_ref() {
                    if c == ')' {
                        break;
                    }
                }
            } else {
                plain.push(c);
            }
        }
        let slug: String = plain
            .chars()
            .filter_map(|c| match c {
                ' ' => Some('-'),
                c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
                _ => None,
            })
            .flat_map(char::to_lowercase)
            .collect();
        let mut unique = slug.clone();
        let mut n = 0;
        while seen.contains(&unique) {
            n += 1;
            unique = format!("{slug}-{n}");
        }
        seen.insert(unique);
    }
    seen
}

#[test]
fn every_relative_link_of_the_documentation_resolves() {
    let files = markdown_files();
    assert!(files.len() >= 10, "the docs are there: {files:?}");
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let dir = file.parent().unwrap();
        for (number, line) in prose_lines(&text) {
            for target in link_targets(line) {
                if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
                    continue;
                }
                checked += 1;
                let (path, anchor) = match target.split_once('#') {
                    Some((p, a)) => (p, Some(a)),
                    None => (target.as_str(), None),
                };
                let resolved = if path.is_empty() { file.clone() } else { dir.join(path) };
                let at = format!("{}:{number}: {target}", file.strip_prefix(root()).unwrap().display());
                if !resolved.exists() {
                    broken.push(format!("{at} (no such file)"));
                    continue;
                }
                if let Some(anchor) = anchor {
                    let Ok(target_text) = std::fs::read_to_string(&resolved) else {
                        broken.push(format!("{at} (an anchor into something that is not a text file)"));
                        continue;
                    };
                    if !anchors(&target_text).contains(anchor) {
                        broken.push(format!("{at} (no heading with that anchor)"));
                    }
                }
            }
        }
    }
    assert!(checked > 50, "links were found: {checked}");
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_anchor_of_a_heading_is_githubs() {
    let text = "# taskplace\n## 9. Decisions beyond the paper\n### 9.1 Gravity, in the world frame\n\
                ## `optimizer.share_k` and [more](x.md)\n## Restarts\n## Restarts\n```\n# not a heading\n```\n";
    let got = anchors(text);
    for a in [
        "taskplace",
        "9-decisions-beyond-the-paper",
        "91-gravity-in-the-world-frame",
        "optimizershare_k-and-more",
        "restarts",
        "restarts-1",
    ] {
        assert!(got.contains(a), "{a} in {got:?}");
    }
    assert!(!got.contains("not-a-heading"));
    assert_eq!(
        link_targets("see [a](x.md#b) and `[c](d)` ![e](f.png \"t\")"),
        ["x.md#b", "f.png"]
    );
}

#[test]
fn the_readmes_test_command_is_the_one_ci_runs() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let block = readme
        .split("## Two commands")
        .nth(1)
        .and_then(|s| s.split("```sh").nth(1))
        .and_then(|s| s.split("```").next())
        .expect("the README has a Two commands section with a sh block");
    let commands: Vec<&str> = block
        .lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .filter(|l| !l.is_empty())
        .collect();
    assert_eq!(commands.len(), 2, "two commands: {commands:?}");
    assert!(
        commands[0].ends_with("serve"),
        "the first starts the service: {}",
        commands[0]
    );
    let ci = std::fs::read_to_string(root().join(".ci/run")).unwrap();
    assert!(
        ci.lines().any(|l| l.trim() == commands[1]),
        "`.ci/run` runs the README's test command `{}`",
        commands[1]
    );
    assert!(
        readme.lines().count() <= 250,
        "the README stays short: {} lines",
        readme.lines().count()
    );
}

#[test]
fn the_source_cites_its_own_documents_not_issues() {
    let mut files = Vec::new();
    for dir in ["src", "tests", "benches", "examples", "console"] {
        files.extend(files_under(&root().join(dir), "rs"));
        files.extend(files_under(&root().join(dir), "js"));
    }
    files.extend(markdown_files());
    // This file names what it looks for.
    files.retain(|f| !f.ends_with("tests/docs.rs") && !f.ends_with("CHANGELOG.md"));
    assert!(files.len() > 50, "files were read: {}", files.len());
    let mut found = Vec::new();
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        for (i, line) in text.lines().enumerate() {
            let lower = line.to_lowercase();
            let issue = lower
                .match_indices("issue ")
                .any(|(at, _)| lower[at + 6..].chars().next().is_some_and(|c| c.is_ascii_digit()));
            let readme_section = line.contains("README, \"") || line.contains("README \"");
            if issue || readme_section || line.contains("METHOD.md") || line.contains("METHOD §") {
                found.push(format!(
                    "{}:{}: {}",
                    file.strip_prefix(root()).unwrap().display(),
                    i + 1,
                    line.trim()
                ));
            }
        }
    }
    assert!(found.is_empty(), "cite docs/ instead:\n{}", found.join("\n"));
}
