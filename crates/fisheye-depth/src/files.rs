//! Opening the files a command is given (replays, calibrations, configs, models, arrays): only
//! regular files, and never a blocking open.
//!
//! `File::open` on a FIFO with no writer blocks for ever, and a character device such as
//! `/dev/zero` reads without end, so every input file goes through [`open_regular`] (or
//! [`check_regular`] where a library opens the path itself): the path's type is looked at before
//! it is opened, and the open itself is non-blocking, so a FIFO swapped in between is still
//! refused instead of waited on. V4L2 devices are opened by `capture::v4l2` by their own path.
//! Callers wrap the `io::Error` with the path (their error names the file); its kind is
//! `InvalidInput` for a file of the wrong type and `FileTooLarge` past a read limit.
//!
//! Outputs go through [`create_output`]: a FIFO nobody reads would block the open for ever, so
//! it is opened without blocking and refused when it has no reader (a pipe with a reader, such
//! as a shell's `| jq` behind `/dev/stdout`, is written as usual).

use std::fs::{File, FileType, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// A path that is not a regular file.
#[derive(Debug, thiserror::Error)]
#[error("is {found}, expected a regular file")]
pub struct NotRegular {
    /// What the path is: `a FIFO (named pipe)`, `a directory`, `a character device`, ...
    pub found: &'static str,
}

/// A file longer than its reader allows.
#[derive(Debug, thiserror::Error)]
#[error("holds more than {max_bytes} bytes, the most this file may hold")]
pub struct TooLarge {
    pub max_bytes: u64,
}

fn describe(kind: FileType) -> &'static str {
    if kind.is_dir() {
        "a directory"
    } else if kind.is_fifo() {
        "a FIFO (named pipe)"
    } else if kind.is_socket() {
        "a socket"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else {
        "not a regular file"
    }
}

fn refuse(kind: FileType) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        NotRegular {
            found: describe(kind),
        },
    )
}

/// Refuses a path that is not a regular file (after symbolic links), without opening it: for
/// libraries that open the path themselves. `NotFound` where nothing is there.
pub fn check_regular(path: &Path) -> io::Result<()> {
    let kind = std::fs::metadata(path)?.file_type();
    if kind.is_file() {
        Ok(())
    } else {
        Err(refuse(kind))
    }
}

/// Opens a regular file for reading; anything else (FIFO, socket, device, directory) is refused
/// before it is opened, and the open does not block.
pub fn open_regular(path: &Path) -> io::Result<File> {
    check_regular(path)?;
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32)
        .open(path)?;
    // The path may have changed between the look and the open.
    let kind = file.metadata()?.file_type();
    if !kind.is_file() {
        return Err(refuse(kind));
    }
    let flags = rustix::fs::fcntl_getfl(&file)?;
    rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK)?;
    Ok(file)
}

/// A FIFO output with no process reading it.
#[derive(Debug, thiserror::Error)]
#[error(
    "is a FIFO (named pipe) that no process reads; expected a regular file or a pipe with a reader"
)]
pub struct NoReader;

/// Creates (or truncates) an output file for writing without blocking on a FIFO: one with no
/// reader is refused (`InvalidInput`, [`NoReader`]) instead of waited on.
pub fn create_output(path: &Path) -> io::Result<File> {
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32)
        .open(path)
        .map_err(|error| {
            // ENXIO: a FIFO opened for writing without a reader (open(2)).
            if error.raw_os_error() == Some(rustix::io::Errno::NXIO.raw_os_error()) {
                io::Error::new(io::ErrorKind::InvalidInput, NoReader)
            } else {
                error
            }
        })?;
    let flags = rustix::fs::fcntl_getfl(&file)?;
    rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK)?;
    Ok(file)
}

/// Writes `bytes` to the output at `path` ([`create_output`]).
pub fn write_output(path: &Path, bytes: &[u8]) -> io::Result<()> {
    use std::io::Write as _;
    create_output(path)?.write_all(bytes)
}

/// The largest image file read (replayed frames, eval's labels and frames): a 16k x 16k 8-bit
/// frame stored uncompressed is 256 MiB; camera frames are a few MiB at most.
pub const MAX_IMAGE_FILE_BYTES: u64 = 256 << 20;

/// Reads a whole regular file of at most `max_bytes`.
pub fn read_regular(path: &Path, max_bytes: u64) -> io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    read_regular_into(path, max_bytes, &mut bytes)?;
    Ok(bytes)
}

/// [`read_regular`] into a caller's buffer (cleared first; its memory is reused, so a reader of
/// one file per frame allocates nothing once the buffer has grown).
pub fn read_regular_into(path: &Path, max_bytes: u64, bytes: &mut Vec<u8>) -> io::Result<()> {
    bytes.clear();
    let file = open_regular(path)?;
    // One byte past the cap tells a file at the cap from a longer one.
    file.take(max_bytes.saturating_add(1)).read_to_end(bytes)?;
    if bytes.len() as u64 > max_bytes {
        bytes.clear();
        return Err(io::Error::new(
            io::ErrorKind::FileTooLarge,
            TooLarge { max_bytes },
        ));
    }
    Ok(())
}

/// Reads a whole regular UTF-8 file of at most `max_bytes`.
pub fn read_regular_to_string(path: &Path, max_bytes: u64) -> io::Result<String> {
    String::from_utf8(read_regular(path, max_bytes)?)
        .map_err(|error| io::Error::new(io::ErrorKind::InvalidData, error))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn mkfifo(path: &Path) {
        let status = std::process::Command::new("mkfifo")
            .arg(path)
            .status()
            .unwrap();
        assert!(status.success());
    }

    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe.raw");
        mkfifo(&fifo);
        for error in [
            open_regular(&fifo).unwrap_err(),
            check_regular(&fifo).unwrap_err(),
            read_regular(&fifo, 10).unwrap_err(),
        ] {
            assert_eq!(error.kind(), io::ErrorKind::InvalidInput);
            assert!(error.to_string().contains("FIFO"), "{error}");
        }
    }

    #[test]
    fn devices_and_directories_are_refused_and_files_read_up_to_their_cap() {
        let dir = tempfile::tempdir().unwrap();
        let error = open_regular(dir.path()).unwrap_err();
        assert!(error.to_string().contains("a directory"), "{error}");
        let error = read_regular(Path::new("/dev/zero"), 10).unwrap_err();
        assert!(error.to_string().contains("character device"), "{error}");
        let file = dir.path().join("ten.bin");
        std::fs::write(&file, [1u8; 10]).unwrap();
        assert_eq!(read_regular(&file, 10).unwrap().len(), 10);
        let error = read_regular(&file, 9).unwrap_err();
        assert_eq!(error.kind(), io::ErrorKind::FileTooLarge);
        let missing = open_regular(&dir.path().join("missing")).unwrap_err();
        assert_eq!(missing.kind(), io::ErrorKind::NotFound);
    }

    #[test]
    fn an_output_fifo_without_a_reader_is_refused_at_once_and_files_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("out.fifo");
        mkfifo(&fifo);
        let error = create_output(&fifo).unwrap_err();
        assert_eq!(error.kind(), io::ErrorKind::InvalidInput);
        assert!(error.to_string().contains("no process reads"), "{error}");
        let file = dir.path().join("out.json");
        write_output(&file, b"{}").unwrap();
        write_output(&file, b"[]").unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"[]");
    }
}
