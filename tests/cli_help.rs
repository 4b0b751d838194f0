//! The command line's help is in words: `--help` of the tool and of every subcommand names no code
//! path and holds no rustdoc link.

mod common;

/// The subcommands `permap --help` lists.
fn subcommands() -> Vec<String> {
    let out = common::permap_with_env(&["--help"], &[]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let commands = text.split("Commands:").nth(1).expect("permap --help lists its commands");
    commands
        .lines()
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .filter(|&c| c != "help")
        .map(String::from)
        .collect()
}

/// What in `text` reads as code rather than words.
fn code_in(text: &str) -> Vec<String> {
    ["[`", "`]", "crate::", "permap::", "super::", "self::", "](#", ".rs"]
        .iter()
        .flat_map(|bad| text.lines().filter(move |l| l.contains(bad)).map(move |l| format!("{bad:?} in {:?}", l.trim())))
        .collect()
}

#[test]
fn every_help_text_is_in_words() {
    let commands = subcommands();
    assert!(commands.len() >= 9, "found only {commands:?}");
    let mut bad = Vec::new();
    for args in std::iter::once(vec!["--help".to_string()]).chain(commands.iter().map(|c| vec![c.clone(), "--help".into()])) {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = common::permap_with_env(&refs, &[]);
        assert!(out.status.success(), "permap {} failed", args.join(" "));
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Usage:"), "permap {} prints no usage", args.join(" "));
        bad.extend(code_in(&text).into_iter().map(|b| format!("permap {}: {b}", args.join(" "))));
    }
    assert!(bad.is_empty(), "help text with code in it:\n{}", bad.join("\n"));
}

#[test]
fn the_check_finds_a_rustdoc_link() {
    assert!(!code_in("  circles: the paper's ([`crate::sim::World::generate`])").is_empty());
    assert!(code_in("  circles: the paper's: disc occluders in an open square").is_empty());
}
