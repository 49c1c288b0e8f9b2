//! A model on the command line: `NAME=PROGRAM ARGS`, split as a shell would split words (single
//! and double quotes, backslashes), with the program and any argument that names an existing file
//! made absolute: the program runs in a fresh work directory, where relative paths mean nothing.

use std::path::{Path, PathBuf};

use common::problems::external::valid_model_name;

/// A program model's command: its name, the program and its arguments.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelCommand {
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<String>,
}

/// Splits `text` into words: whitespace separates, `'...'` is literal, `"..."` allows `\"` and
/// `\\`, a backslash outside quotes takes the next character as is.
pub fn split_words(text: &str) -> Result<Vec<String>, String> {
    let mut words = Vec::new();
    let mut word: Option<String> = None;
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        match c {
            c if c.is_whitespace() => words.extend(word.take()),
            '\'' => {
                let w = word.get_or_insert_with(String::new);
                loop {
                    match chars.next() {
                        Some('\'') => break,
                        Some(c) => w.push(c),
                        None => return Err("a single quote is not closed".into()),
                    }
                }
            }
            '"' => {
                let w = word.get_or_insert_with(String::new);
                loop {
                    match chars.next() {
                        Some('"') => break,
                        Some('\\') => match chars.next() {
                            Some(c @ ('"' | '\\')) => w.push(c),
                            Some(c) => {
                                w.push('\\');
                                w.push(c);
                            }
                            None => return Err("a double quote is not closed".into()),
                        },
                        Some(c) => w.push(c),
                        None => return Err("a double quote is not closed".into()),
                    }
                }
            }
            '\\' => match chars.next() {
                Some(c) => word.get_or_insert_with(String::new).push(c),
                None => return Err("a backslash ends the command".into()),
            },
            c => word.get_or_insert_with(String::new).push(c),
        }
    }
    words.extend(word);
    Ok(words)
}

impl ModelCommand {
    /// Parses `NAME=PROGRAM ARGS`; relative paths are taken from `cwd`.
    pub fn parse(text: &str, cwd: &Path) -> Result<Self, String> {
        let (name, command) = text
            .split_once('=')
            .ok_or_else(|| format!("model `{}` is not NAME=PROGRAM [ARGS]", protocol::printable(text, 60)))?;
        let name = name.trim();
        if !valid_model_name(name) {
            return Err(format!(
                "model name `{}` is not 1 to 64 bytes of [A-Za-z0-9_.-]",
                protocol::printable(name, 60)
            ));
        }
        let mut words = split_words(command).map_err(|e| format!("model {name}: {e}"))?.into_iter();
        let program = words.next().ok_or_else(|| format!("model {name}: no program after `{name}=`"))?;
        // A bare name is looked up on PATH when it runs; a path is made absolute now.
        let program = if program.contains('/') {
            let path = cwd.join(&program);
            if !path.is_file() {
                return Err(format!("model {name}: program {} is not a file", path.display()));
            }
            path
        } else {
            PathBuf::from(program)
        };
        let args = words
            .map(|arg| {
                let path = cwd.join(&arg);
                if Path::new(&arg).is_relative() && !arg.starts_with('-') && path.is_file() {
                    path.display().to_string()
                } else {
                    arg
                }
            })
            .collect();
        Ok(Self { name: name.to_string(), program, args })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_split_like_a_shell() {
        let w = |t: &str| split_words(t).unwrap();
        assert_eq!(w("python3  model.py --fast"), ["python3", "model.py", "--fast"]);
        assert_eq!(w(r#"sh -c 'echo "a b"; exit 3'"#), ["sh", "-c", r#"echo "a b"; exit 3"#]);
        assert_eq!(w(r#"a "b \"c\" \\ \n" d\ e ''"#), ["a", r#"b "c" \ \n"#, "d e", ""]);
        assert!(split_words("'open").is_err() && split_words("\"open").is_err() && split_words("end\\").is_err());
    }

    #[test]
    fn a_model_names_its_program_and_relative_files_become_absolute() {
        let dir = std::env::temp_dir().join(format!("model-command-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("model.py"), "print(1)\n").unwrap();
        let m = ModelCommand::parse("quarter_car=python3 model.py --gain 2 missing.txt", &dir).unwrap();
        assert_eq!(m.name, "quarter_car");
        assert_eq!(m.program, PathBuf::from("python3"));
        assert_eq!(
            m.args,
            [dir.join("model.py").display().to_string(), "--gain".into(), "2".into(), "missing.txt".into()]
        );
        let m = ModelCommand::parse("m=./model.py", &dir).unwrap();
        assert_eq!(m.program, dir.join("./model.py"));
        for (bad, needle) in [
            ("no-equals", "is not NAME=PROGRAM"),
            ("a/b=python3", "model name `a/b`"),
            ("m=", "no program"),
            ("m=./absent.sh", "is not a file"),
            ("m=sh -c 'x", "not closed"),
        ] {
            let err = ModelCommand::parse(bad, &dir).unwrap_err();
            assert!(err.contains(needle), "{bad}: {err}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
