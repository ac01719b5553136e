//! Helpers of the unit tests (test builds only).

use std::path::{Path, PathBuf};

/// A scratch directory of one test, removed when it goes out of scope, so that a test run
/// leaves nothing in the temporary directory. Its name carries the process ID, so tests of
/// concurrent runs never share one (and `twip clean` can tell a dead run's from a live one's).
#[derive(Debug)]
pub(crate) struct ScratchDir(PathBuf);

impl ScratchDir {
    /// `twip_{kind}_{name}_{pid}` in the temporary directory, new and empty.
    pub(crate) fn new(kind: &str, name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("twip_{kind}_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("a scratch directory");
        ScratchDir(dir)
    }
}

impl std::ops::Deref for ScratchDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for ScratchDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scratch_directory_is_removed_with_its_files() {
        let dir = ScratchDir::new("unit", "scratch");
        let path = dir.to_path_buf();
        std::fs::create_dir_all(path.join("a/b")).unwrap();
        std::fs::write(path.join("a/b/c"), "x").unwrap();
        drop(dir);
        assert!(!path.exists());
    }

    /// No unit test makes its own files in the temporary directory: every one goes through
    /// [`ScratchDir`], which removes them (a test run used to leave 20 folders in /tmp).
    #[test]
    fn unit_tests_make_their_scratch_files_through_scratch_dir() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut offenders = vec![];
        let mut stack = vec![src];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "rs") && !p.ends_with("testing.rs") {
                    let text = std::fs::read_to_string(&p).unwrap();
                    // Only the test modules: the library's own uses (a plan's base) are not
                    // files made.
                    if let Some((_, tests)) = text.split_once("#[cfg(test)]")
                        && tests.contains("temp_dir().join(")
                    {
                        offenders.push(p.display().to_string());
                    }
                }
            }
        }
        assert!(
            offenders.is_empty(),
            "scratch files outside ScratchDir in {offenders:?}"
        );
    }
}
