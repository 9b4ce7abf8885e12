//! legacy VTK POLYDATA (placeholder while being written).
use crate::{FormatError, Tractogram, Warning, WriteOptions};
use std::path::Path;
pub(crate) fn read(path: &Path) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    Err(FormatError::unsupported(path, "vtk not yet"))
}
pub(crate) fn write(path: &Path, _t: &Tractogram, _o: &WriteOptions) -> Result<Vec<Warning>, FormatError> {
    Err(FormatError::unsupported(path, "vtk not yet"))
}
