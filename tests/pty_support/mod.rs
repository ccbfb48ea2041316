//! A real pseudo-terminal pair for serial-link tests, opened with openpty(3).
#![allow(dead_code)]

/// A PTY standing in for a USB serial adapter, behind a stable symlink as /dev/serial/by-id/
/// gives one: unplugging closes the master (the bridge's reads fail with EIO) and removes the
/// link; plugging in makes a new PTY behind the same name.
pub struct Pty {
    pub master: std::fs::File,
    _slave: std::fs::File,
}

pub fn open_pty(link_path: &std::path::Path) -> Pty {
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty writes two fds and a NUL-terminated name into the buffers we own.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            name.as_mut_ptr(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty failed");
    for fd in [master, slave] {
        // SAFETY: fd is ours; termios is plain data filled by tcgetattr.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            libc::tcgetattr(fd, &mut t);
            libc::cfmakeraw(&mut t);
            libc::tcsetattr(fd, libc::TCSANOW, &t);
        }
    }
    // SAFETY: name was NUL-terminated by openpty.
    let name = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    let _ = std::fs::remove_file(link_path);
    std::os::unix::fs::symlink(&name, link_path).unwrap();
    // SAFETY: the fds came from openpty and are owned by nothing else.
    unsafe {
        Pty {
            master: std::fs::File::from_raw_fd(master),
            _slave: std::fs::File::from_raw_fd(slave),
        }
    }
}
