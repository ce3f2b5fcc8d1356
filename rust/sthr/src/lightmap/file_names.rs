//! Lightmap file names: one plain, portable stem per object (the add-on's rules), refused where
//! Windows cannot hold it or where two objects' files would differ only in case.

use super::*;

/// Longest file-name stem kept from an object name.
pub(super) const MAX_STEM: usize = 120;

/// File names Windows reserves for devices, whatever the extension (`con.exr` too). They are
/// refused on every system, so that a bake folder made on one opens on every other; the
/// add-on refuses the same (`blender/lightmaps.py`, `WINDOWS_RESERVED`).
pub(super) const WINDOWS_RESERVED: [&str; 24] = [
    "CON", "PRN", "AUX", "NUL", "COM0", "COM1", "COM2", "COM3", "COM4", "COM5", "COM6", "COM7",
    "COM8", "COM9", "LPT0", "LPT1", "LPT2", "LPT3", "LPT4", "LPT5", "LPT6", "LPT7", "LPT8", "LPT9",
];

/// Why `file`, the lightmap file of stem `stem`, cannot be a file name on Windows, or `None`
/// if it can: a reserved device name (the part before the first dot, any case, as in
/// `con.exr`), a character of `<>:"/\|?*` or a control character, a trailing dot or space.
pub(super) fn windows_problem(stem: &str, file: &str) -> Option<String> {
    if let Some(c) = file
        .chars()
        .find(|&c| c.is_control() || "<>:\"/\\|?*".contains(c))
    {
        return Some(format!(
            "'{}' contains {c:?}, which Windows does not allow in file names; rename the object",
            file.escape_debug()
        ));
    }
    if file.ends_with(['.', ' ']) {
        return Some(format!(
            "'{file}' ends in a dot or a space, which Windows does not allow; rename the object"
        ));
    }
    let device = file.split('.').next().unwrap_or(file).trim_end_matches(' ');
    if WINDOWS_RESERVED
        .iter()
        .any(|r| r.eq_ignore_ascii_case(device))
    {
        return Some(format!(
            "'{stem}.####.exr' is a device name on Windows; rename the object"
        ));
    }
    None
}

/// File-name stem of an object's lightmaps: [`safe_name`], at most 120 characters.
pub(super) fn stem(object: &str) -> String {
    safe_name(object).chars().take(MAX_STEM).collect()
}

/// File name of an object's lightmap at Blender frame number `frame`:
/// `<safe object name>.<frame:04>.exr` (see [`safe_name`]; at most 120 characters of stem).
/// Characters other than ASCII letters, digits, `-`, `_` and `.` become `_`; a name that would
/// still be unusable on Windows (a device name such as `CON` or `con.exr`) is refused.
///
/// # Errors
/// [`Error::InvalidSettings`] for a negative frame number (image sequences cannot name it);
/// [`Error::InvalidFileName`], naming the object, for a name Windows cannot hold.
pub fn file_name(object: &str, frame: i64) -> Result<String> {
    if frame < 0 {
        return Err(invalid(
            "frame",
            frame,
            "lightmap sequences need frame numbers ≥ 0",
        ));
    }
    let stem = stem(object);
    let file = format!("{stem}.{frame:04}.exr");
    match windows_problem(&stem, &file) {
        Some(reason) => Err(Error::InvalidFileName {
            object: object.to_string(),
            reason,
        }),
        None => Ok(file),
    }
}

/// Check that the lightmap files of `objects` can be written on every system: each name
/// passes [`file_name`], and no two give file names that differ only in case (one file on
/// Windows' and macOS' file systems: `Box` and `box`) or not at all (`a b` and `a_b`).
/// The add-on checks the same before a bake (`blender/lightmaps.py`, `_check_names`).
///
/// # Errors
/// [`Error::InvalidFileName`]; [`Error::FileNameClash`] naming both objects.
pub fn check_file_names<'a>(objects: impl IntoIterator<Item = &'a str>) -> Result<()> {
    let mut seen: std::collections::HashMap<String, &str> = std::collections::HashMap::new();
    for object in objects {
        file_name(object, 0)?;
        // Stems are ASCII (safe_name), so ASCII lower case is the file systems' case folding.
        match seen.entry(stem(object).to_ascii_lowercase()) {
            std::collections::hash_map::Entry::Occupied(first) => {
                let first = *first.get();
                return Err(Error::FileNameClash {
                    first: first.to_string(),
                    second: object.to_string(),
                    stem: stem(object),
                });
            }
            std::collections::hash_map::Entry::Vacant(slot) => {
                slot.insert(object);
            }
        }
    }
    Ok(())
}
