//! The README and the docs book hold together: every relative link and image in README.md (and
//! recordings/README.md, which points into the book) and in the pages under docs/src/ resolves to an existing file, every `#anchor` to a heading of
//! the page it names (ids made as mdBook and GitHub make them), and every page is listed in
//! docs/src/SUMMARY.md. (The ROS 2 page's channel table is checked in `msgs::channels`.)

use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

const README: &str = "README.md";
const RECORDINGS_README: &str = "recordings/README.md";
const BOOK_SRC: &str = "docs/src";
const SUMMARY: &str = "docs/src/SUMMARY.md";

/// Where the checked files come from: the repository on disk, or a map in memory for the
/// checker's own tests. Paths are relative to the repository root.
trait Files {
    fn exists(&self, path: &Path) -> bool;
    fn read(&self, path: &Path) -> Option<String>;
}

struct Repository(PathBuf);

impl Files for Repository {
    fn exists(&self, path: &Path) -> bool {
        self.0.join(path).exists()
    }
    fn read(&self, path: &Path) -> Option<String> {
        std::fs::read_to_string(self.0.join(path)).ok()
    }
}

/// In memory: every file with its text (an empty text for a picture); a folder exists when a
/// file lies under it.
impl Files for BTreeMap<PathBuf, String> {
    fn exists(&self, path: &Path) -> bool {
        self.contains_key(path) || self.keys().any(|file| file.starts_with(path))
    }
    fn read(&self, path: &Path) -> Option<String> {
        self.get(path).cloned()
    }
}

/// One link or image of a page: its target as written and the line it is on.
struct Link {
    target: String,
    line: usize,
}

fn parser(markdown: &str) -> Parser<'_> {
    Parser::new_ext(
        markdown,
        Options::ENABLE_TABLES | Options::ENABLE_HEADING_ATTRIBUTES,
    )
}

fn links(markdown: &str) -> Vec<Link> {
    parser(markdown)
        .into_offset_iter()
        .filter_map(|(event, range)| match event {
            Event::Start(Tag::Link { dest_url, .. })
            | Event::Start(Tag::Image { dest_url, .. }) => Some(Link {
                target: dest_url.to_string(),
                line: markdown[..range.start].matches('\n').count() + 1,
            }),
            _ => None,
        })
        .collect()
}

/// A heading's id as mdBook makes it (GitHub's is the same for these pages): the text
/// lower-cased, whitespace to `-`, everything but letters, digits, `-` and `_` dropped.
fn heading_id(text: &str) -> String {
    text.chars()
        .filter_map(|c| {
            if c.is_alphanumeric() || c == '_' || c == '-' {
                Some(c.to_ascii_lowercase())
            } else if c.is_whitespace() {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

/// The anchors a page offers: one per heading (an explicit `{#id}` wins), a repeated id
/// numbered `-1`, `-2`, ... as mdBook and GitHub number them.
fn anchors(markdown: &str) -> BTreeSet<String> {
    let mut ids = BTreeSet::new();
    let mut heading: Option<(Option<String>, String)> = None;
    for event in parser(markdown) {
        match event {
            Event::Start(Tag::Heading { id, .. }) => {
                heading = Some((id.map(|id| id.to_string()), String::new()))
            }
            Event::Text(text) | Event::Code(text) => {
                if let Some((_, heading_text)) = heading.as_mut() {
                    heading_text.push_str(&text);
                }
            }
            Event::End(TagEnd::Heading(_)) => {
                if let Some((explicit, text)) = heading.take() {
                    let base = explicit.unwrap_or_else(|| heading_id(&text));
                    let mut id = base.clone();
                    let mut n = 1;
                    while ids.contains(&id) {
                        id = format!("{base}-{n}");
                        n += 1;
                    }
                    ids.insert(id);
                }
            }
            _ => {}
        }
    }
    ids
}

/// `base` joined with a relative `target`, `.` and `..` resolved without the file system.
fn resolve(base: &Path, target: &str) -> Option<PathBuf> {
    let mut path = PathBuf::new();
    for component in base.join(target).components() {
        match component {
            Component::Normal(part) => path.push(part),
            Component::CurDir => {}
            Component::ParentDir => {
                if !path.pop() {
                    return None; // above the repository root
                }
            }
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(path)
}

fn is_external(target: &str) -> bool {
    target.contains("://") || target.starts_with("mailto:")
}

/// Every broken link of `pages`, as `page:line: target: why`.
fn broken_links(files: &impl Files, pages: &[PathBuf]) -> Vec<String> {
    let mut broken = Vec::new();
    for page in pages {
        let Some(text) = files.read(page) else {
            broken.push(format!("{}: cannot be read", page.display()));
            continue;
        };
        let dir = page.parent().unwrap_or(Path::new(""));
        for link in links(&text) {
            let mut why = |reason: &str| {
                broken.push(format!(
                    "{}:{}: `{}`: {reason}",
                    page.display(),
                    link.line,
                    link.target
                ))
            };
            if is_external(&link.target) {
                continue;
            }
            if link.target.is_empty() {
                // `- [Title]()` is a draft chapter in SUMMARY.md; anywhere else a slip.
                if page != Path::new(SUMMARY) {
                    why("empty link");
                }
                continue;
            }
            if link.target.starts_with('/') {
                why("absolute path: links must be relative");
                continue;
            }
            let (file, anchor) = match link.target.split_once('#') {
                Some((file, anchor)) => (file, Some(anchor)),
                None => (link.target.as_str(), None),
            };
            let target = if file.is_empty() {
                page.clone()
            } else {
                match resolve(dir, file) {
                    Some(target) => target,
                    None => {
                        why("leads out of the repository");
                        continue;
                    }
                }
            };
            if !files.exists(&target) {
                why("no such file");
                continue;
            }
            if let Some(anchor) = anchor {
                let is_markdown = target.extension().is_some_and(|e| e == "md");
                match files.read(&target).filter(|_| is_markdown) {
                    Some(target_text) if anchors(&target_text).contains(anchor) => {}
                    Some(_) => why("no heading with this anchor"),
                    None => why("an anchor into a file that is not a Markdown page"),
                }
            }
        }
    }
    broken
}

/// The pages under the book's source folder that SUMMARY.md does not list.
fn unlisted_pages(files: &impl Files, book_pages: &[PathBuf]) -> Vec<String> {
    let summary = files.read(Path::new(SUMMARY)).unwrap_or_default();
    let listed: BTreeSet<PathBuf> = links(&summary)
        .iter()
        .filter(|link| !link.target.is_empty() && !is_external(&link.target))
        .filter_map(|link| {
            let file = link.target.split('#').next().unwrap_or_default();
            resolve(Path::new(BOOK_SRC), file)
        })
        .collect();
    book_pages
        .iter()
        .filter(|page| page.as_path() != Path::new(SUMMARY) && !listed.contains(*page))
        .map(|page| format!("{} is not listed in {SUMMARY}", page.display()))
        .collect()
}

fn markdown_files_under(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(root.join(dir))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().file_name())
        .collect();
    entries.sort();
    for name in entries {
        let path = dir.join(name);
        if root.join(&path).is_dir() {
            markdown_files_under(root, &path, out);
        } else if path.extension().is_some_and(|e| e == "md") {
            out.push(path);
        }
    }
}

fn repository() -> (Repository, Vec<PathBuf>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut book_pages = Vec::new();
    markdown_files_under(&root, Path::new(BOOK_SRC), &mut book_pages);
    (Repository(root), book_pages)
}

#[test]
fn every_relative_link_of_the_readme_and_the_book_resolves() {
    let (repo, book_pages) = repository();
    assert!(
        book_pages.contains(&PathBuf::from(SUMMARY)),
        "{SUMMARY} is missing"
    );
    let mut pages = vec![PathBuf::from(README), PathBuf::from(RECORDINGS_README)];
    pages.extend(book_pages);
    let broken = broken_links(&repo, &pages);
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn every_book_page_is_listed_in_the_summary() {
    let (repo, book_pages) = repository();
    let unlisted = unlisted_pages(&repo, &book_pages);
    assert!(unlisted.is_empty(), "{}", unlisted.join("\n"));
}

/// A small repository in memory: a README, a book of two pages and a draft, a picture.
fn example() -> BTreeMap<PathBuf, String> {
    [
        (
            README,
            "# Example\n\nSee [the node](docs/src/node.md#setpoints-and-time) and\n\
             ![a figure](docs/figure.png), or [the web](https://example.org/x.md).\n",
        ),
        (
            SUMMARY,
            "# Summary\n\n[Introduction](intro.md)\n\n- [The node](node.md)\n- [Study]()\n",
        ),
        (
            "docs/src/intro.md",
            "# Introduction\n\n[Back](../../README.md), [down](#introduction), [code](../../src/).\n",
        ),
        (
            "docs/src/node.md",
            "# The node\n\n## Setpoints and time\n\n### `/clock`\n\n## Setpoints and time\n",
        ),
        ("docs/figure.png", ""),
        ("src/lib.rs", ""),
    ]
    .into_iter()
    .map(|(path, text)| (PathBuf::from(path), text.to_string()))
    .collect()
}

fn pages_of(files: &BTreeMap<PathBuf, String>) -> Vec<PathBuf> {
    files
        .keys()
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .cloned()
        .collect()
}

fn book_pages_of(files: &BTreeMap<PathBuf, String>) -> Vec<PathBuf> {
    pages_of(files)
        .into_iter()
        .filter(|p| p.starts_with(BOOK_SRC))
        .collect()
}

#[test]
fn the_example_passes() {
    let files = example();
    assert_eq!(
        broken_links(&files, &pages_of(&files)),
        Vec::<String>::new()
    );
    assert_eq!(
        unlisted_pages(&files, &book_pages_of(&files)),
        Vec::<String>::new()
    );
}

#[test]
fn heading_ids_are_made_as_mdbook_makes_them() {
    let ids = anchors(&example()[Path::new("docs/src/node.md")]);
    let expected = [
        "the-node",
        "setpoints-and-time",
        "clock",
        "setpoints-and-time-1",
    ];
    assert_eq!(ids, expected.iter().map(|s| s.to_string()).collect());
    assert_eq!(
        heading_id("MCAP layout: time, `log_time` & QoS"),
        "mcap-layout-time-log_time--qos"
    );
}

/// Breaks the example with one edit and returns what the checker says about it.
fn broken_after(edit: impl FnOnce(&mut BTreeMap<PathBuf, String>)) -> Vec<String> {
    let mut files = example();
    edit(&mut files);
    let mut found = broken_links(&files, &pages_of(&files));
    found.extend(unlisted_pages(&files, &book_pages_of(&files)));
    found
}

fn replace(files: &mut BTreeMap<PathBuf, String>, page: &str, from: &str, to: &str) {
    let text = files.get_mut(Path::new(page)).unwrap();
    assert!(text.contains(from));
    *text = text.replace(from, to);
}

#[test]
fn each_broken_link_is_reported_with_page_line_and_reason() {
    let intro = "docs/src/intro.md";
    // (page, text, its replacement, what the checker must say)
    let cases = [
        (
            README,
            "docs/src/node.md#",
            "docs/src/nodes.md#",
            "README.md:3: `docs/src/nodes.md#setpoints-and-time`: no such file",
        ),
        (
            README,
            "#setpoints-and-time",
            "#setpoints",
            "README.md:3: `docs/src/node.md#setpoints`: no heading with this anchor",
        ),
        (
            README,
            "(docs/figure.png)",
            "(docs/figure.svg)",
            "README.md:4: `docs/figure.svg`: no such file",
        ),
        (
            intro,
            "(#introduction)",
            "(#intro)",
            "docs/src/intro.md:3: `#intro`: no heading with this anchor",
        ),
        (
            intro,
            "../../src/",
            "../../lib/",
            "docs/src/intro.md:3: `../../lib/`: no such file",
        ),
        (
            intro,
            "../../src/",
            "../../../src/",
            "docs/src/intro.md:3: `../../../src/`: leads out of the repository",
        ),
        (
            intro,
            "../../src/",
            "/src/",
            "docs/src/intro.md:3: `/src/`: absolute path: links must be relative",
        ),
        (
            intro,
            "(../../README.md)",
            "()",
            "docs/src/intro.md:3: ``: empty link",
        ),
    ];
    for (page, from, to, expected) in cases {
        let found = broken_after(|f| replace(f, page, from, to));
        assert_eq!(found, [expected], "{page}: `{from}` -> `{to}`");
    }
}

#[test]
fn a_missing_image_fails() {
    let found = broken_after(|f| {
        f.remove(Path::new("docs/figure.png"));
    });
    assert_eq!(found, ["README.md:4: `docs/figure.png`: no such file"]);
}

#[test]
fn a_page_missing_from_the_summary_fails() {
    let found = broken_after(|f| {
        f.insert(PathBuf::from("docs/src/tiers.md"), "# Tiers\n".to_string());
    });
    assert_eq!(
        found,
        ["docs/src/tiers.md is not listed in docs/src/SUMMARY.md"]
    );
}
