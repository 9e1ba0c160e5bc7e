//! Whole files in and out: the one place the project reads a scenario file and writes an
//! output. (The rest of this crate does no I/O; this module only touches the file system, and
//! nothing on the decision path calls it.)
//!
//! An output is written whole or not at all: to a temporary file beside it, synced, then renamed
//! into place, so a reader never sees half a file and a failure leaves nothing behind.
//!
//! Every input file (scenario, policy config, ONNX policy, training checkpoint) is read through
//! [`read_bounded`]: a path that is not a regular file (a FIFO, `/dev/zero`, a directory) or
//! is larger than its cap is refused before a byte is read, and a file that grows while it is
//! read is refused at cap + 1 bytes. The zenoh config, which zenoh reads itself, passes
//! [`check_config`] first.

use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::scenario::{Scenario, ScenarioError};

/// Size cap of a scenario file (64 MiB: about 1.5 million tasks as the generator writes them,
/// 15 times the most a scenario may hold).
pub const SCENARIO_FILE_MAX: u64 = 64 << 20;
/// Size cap of a configuration file: a per-robot policy config, a zenoh config (1 MiB).
pub const CONFIG_FILE_MAX: u64 = 1 << 20;
/// Size cap of an ONNX policy file (512 MiB: 128 million f32 weights; the shipped files are
/// under 1 MiB).
pub const POLICY_FILE_MAX: u64 = 512 << 20;

/// What went wrong with which file. `what` names the input as the user gave it
/// (`scenario file`, `policy file`, `--zenoh-config`).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("cannot read {what} {}", .path.display())]
    Read {
        what: String,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{what} {} is not a regular file ({kind}); refused before reading",
        .path.display()
    )]
    NotRegular {
        what: String,
        path: PathBuf,
        kind: &'static str,
    },
    #[error(
        "{what} {} is {size} bytes, over the cap of {cap} bytes ({}); refused before reading",
        .path.display(),
        mib(*.cap)
    )]
    TooLarge {
        what: String,
        path: PathBuf,
        size: u64,
        cap: u64,
    },
    #[error(
        "{what} {} grew past the cap of {cap} bytes ({}) while it was read; refused",
        .path.display(),
        mib(*.cap)
    )]
    Grew {
        what: String,
        path: PathBuf,
        cap: u64,
    },
    #[error("scenario file {} is not valid", .path.display())]
    BadScenario {
        path: PathBuf,
        source: ScenarioError,
    },
    #[error(
        "scenario file {} is a robots' copy (its online tasks are withheld): the world and the \
         local engine need the full scenario",
        .0.display()
    )]
    RobotsCopy(PathBuf),
    #[error("{} is not a file path", .0.display())]
    NotAFile(PathBuf),
    #[error("cannot write {}", .path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn mib(bytes: u64) -> String {
    format!("{} MiB", bytes as f64 / f64::from(1u32 << 20))
}

/// What kind of file system object a non-regular file is, for messages.
fn kind_of(t: fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "a special file"
    }
}

/// Checks, from its metadata alone (symbolic links followed) and without opening it, that
/// `path` is a regular file of at most `cap` bytes. Returns its size.
pub fn check_file(path: &Path, cap: u64, what: &str) -> Result<u64, FileError> {
    let meta = fs::metadata(path).map_err(|source| FileError::Read {
        what: what.to_string(),
        path: path.to_path_buf(),
        source,
    })?;
    check_meta(&meta, path, cap, what)
}

fn check_meta(meta: &fs::Metadata, path: &Path, cap: u64, what: &str) -> Result<u64, FileError> {
    if !meta.is_file() {
        return Err(FileError::NotRegular {
            what: what.to_string(),
            path: path.to_path_buf(),
            kind: kind_of(meta.file_type()),
        });
    }
    if meta.len() > cap {
        return Err(FileError::TooLarge {
            what: what.to_string(),
            path: path.to_path_buf(),
            size: meta.len(),
            cap,
        });
    }
    Ok(meta.len())
}

/// [`check_file`] with [`CONFIG_FILE_MAX`] for an optional configuration file (the zenoh
/// config, which zenoh then reads itself).
pub fn check_config(path: Option<&Path>, what: &str) -> Result<(), FileError> {
    match path {
        Some(p) => check_file(p, CONFIG_FILE_MAX, what).map(|_| ()),
        None => Ok(()),
    }
}

/// Reads the whole file at `path`, refusing (before reading) anything that is not a regular
/// file or is larger than `cap` bytes, and (while reading) a file that grows past `cap`. The
/// error names `what` and the path.
pub fn read_bounded(path: &Path, cap: u64, what: &str) -> Result<Vec<u8>, FileError> {
    let io = |source| FileError::Read {
        what: what.to_string(),
        path: path.to_path_buf(),
        source,
    };
    // The metadata first: opening a FIFO would block until someone writes to it.
    let len = check_file(path, cap, what)?;
    let file = fs::File::open(path).map_err(io)?;
    // Again on what was opened, in case the path changed in between.
    check_meta(&file.metadata().map_err(io)?, path, cap, what)?;
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > cap {
        return Err(FileError::Grew {
            what: what.to_string(),
            path: path.to_path_buf(),
            cap,
        });
    }
    Ok(bytes)
}

/// [`read_bounded`] as UTF-8 text.
pub fn read_bounded_string(path: &Path, cap: u64, what: &str) -> Result<String, FileError> {
    let bytes = read_bounded(path, cap, what)?;
    String::from_utf8(bytes).map_err(|e| FileError::Read {
        what: what.to_string(),
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.utf8_error()),
    })
}

/// Reads and validates a scenario file (at most [`SCENARIO_FILE_MAX`] bytes); the error names
/// the file and the bad field.
/// A robots' copy ([`Scenario::robots_copy`]) is refused: everything but a robot-node needs
/// every task.
pub fn read_scenario(path: &Path) -> Result<Scenario, FileError> {
    let s = read_robots_scenario(path)?;
    if s.withheld.is_some() {
        return Err(FileError::RobotsCopy(path.to_path_buf()));
    }
    Ok(s)
}

/// Reads a scenario for a robot-node: a full scenario or a robots' copy.
pub fn read_robots_scenario(path: &Path) -> Result<Scenario, FileError> {
    let text = read_bounded_string(path, SCENARIO_FILE_MAX, "scenario file")?;
    Scenario::from_json(&text).map_err(|source| FileError::BadScenario {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `contents` to `path` whole: through a temporary file in the same folder (named after
/// the file and this process), synced, and renamed into place; on failure the temporary file is
/// removed and `path` is untouched.
pub fn write_atomic(path: &Path, contents: impl AsRef<[u8]>) -> Result<(), FileError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| FileError::NotAFile(path.to_path_buf()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(contents.as_ref())?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(|source| FileError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// A path's file name (the whole path if it has none), as text: how a model card or a
/// provenance line names a file without the machine's folders.
pub fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// A path's file name without its extension, if it has a non-empty one: the name a written
/// policy file gives itself (`mrta.name`).
pub fn file_stem(path: &Path) -> Option<String> {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
}

/// Lower-case hex SHA-256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("mrta-files-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("scratch dir");
        dir
    }

    #[test]
    fn writes_whole_and_leaves_no_temporary_file() {
        let dir = scratch("write");
        let path = dir.join("out.json");
        write_atomic(&path, "one").expect("write");
        write_atomic(&path, b"two").expect("overwrite");
        assert_eq!(fs::read_to_string(&path).expect("read"), "two");
        let names: Vec<_> = fs::read_dir(&dir).expect("ls").collect();
        assert_eq!(names.len(), 1, "only the file itself: {names:?}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_failed_write_names_the_file_and_leaves_nothing() {
        let dir = scratch("fail");
        let path = dir.join("missing-folder").join("out.json");
        let e = write_atomic(&path, "x").expect_err("no such folder");
        assert!(e.to_string().contains("missing-folder"), "{e}");
        assert_eq!(fs::read_dir(&dir).expect("ls").count(), 0);
        let e = write_atomic(Path::new("/"), "x").expect_err("not a file");
        assert!(matches!(e, FileError::NotAFile(_)), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bad_scenario_names_the_file() {
        let dir = scratch("read");
        let path = dir.join("s.json");
        fs::write(&path, "{}").expect("write");
        let e = read_scenario(&path).expect_err("not a scenario");
        assert!(e.to_string().contains("s.json is not valid"), "{e}");
        let e = read_scenario(&dir.join("none.json")).expect_err("missing");
        assert!(
            e.to_string().starts_with("cannot read scenario file"),
            "{e}"
        );
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn non_regular_files_are_refused_before_reading() {
        let dir = scratch("special");
        for (path, kind) in [
            (Path::new("/dev/zero"), "a character device"),
            (dir.as_path(), "a directory"),
        ] {
            let e = read_bounded(path, 1 << 20, "scenario file").expect_err("refused");
            assert!(
                matches!(&e, FileError::NotRegular { kind: k, .. } if *k == kind),
                "{e}"
            );
            assert!(e.to_string().contains(&path.display().to_string()), "{e}");
        }
        // A symbolic link is followed: its target decides.
        let link = dir.join("zero.onnx");
        std::os::unix::fs::symlink("/dev/zero", &link).expect("symlink");
        let e = read_bounded(&link, 1 << 20, "policy file").expect_err("refused");
        assert!(e.to_string().contains("a character device"), "{e}");
        assert!(e.to_string().starts_with("policy file"), "{e}");
        // A FIFO nobody writes to: refused at once, never opened (opening would block).
        let fifo = dir.join("fifo.json");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .is_ok_and(|s| s.success());
        if made {
            let e = read_scenario(&fifo).expect_err("refused");
            assert!(e.to_string().contains("a FIFO"), "{e}");
        }
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn files_over_the_cap_are_refused() {
        let dir = scratch("cap");
        let path = dir.join("s.json");
        fs::write(&path, "0123456789").expect("write");
        assert_eq!(
            read_bounded(&path, 10, "x").expect("at the cap"),
            b"0123456789"
        );
        let e = read_bounded(&path, 9, "scenario file").expect_err("over");
        assert!(
            matches!(
                e,
                FileError::TooLarge {
                    size: 10,
                    cap: 9,
                    ..
                }
            ),
            "{e}"
        );
        // A sparse file over the scenario cap: refused from its metadata, nothing read.
        let big = dir.join("big.json");
        fs::File::create(&big)
            .and_then(|f| f.set_len(SCENARIO_FILE_MAX + 1))
            .expect("sparse file");
        let e = read_scenario(&big).expect_err("over the cap");
        assert!(
            e.to_string()
                .contains("over the cap of 67108864 bytes (64 MiB)"),
            "{e}"
        );
        // A file whose metadata says 0 bytes and that yields more (as /proc files do, or a file
        // that grows while it is read) stops at cap + 1 bytes.
        let e = read_bounded(Path::new("/proc/self/status"), 16, "x").expect_err("grew");
        assert!(matches!(e, FileError::Grew { cap: 16, .. }), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn sha256_of_abc() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
