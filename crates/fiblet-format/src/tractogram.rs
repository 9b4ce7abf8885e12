//! The in-memory tractogram every reader produces and every writer consumes.

/// Named values attached to every point (`columns` per point) or every streamline.
#[derive(Debug, Clone, PartialEq)]
pub struct DataArray {
    pub name: String,
    /// Values per point (or per streamline); 3 for a colour, 1 for FA.
    pub columns: usize,
    /// Row-major: `data.len() == rows * columns`.
    pub data: Vec<f32>,
}

/// What ties the points to an image: the reference volume's grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialHeader {
    /// Voxel index (0-based, voxel centres) to RAS+ mm.
    pub vox_to_ras: [[f64; 4]; 4],
    pub dimensions: [u32; 3],
    pub voxel_sizes: [f32; 3],
    /// Axis codes such as "RAS" or "LPS"; the order the voxel grid is stored in.
    pub voxel_order: String,
}

impl SpatialHeader {
    /// A header built from an affine the way DIPY/nibabel build a TrackVis header from a
    /// NIfTI reference: voxel sizes are the column norms, voxel order the affine's axis codes.
    pub fn from_affine(vox_to_ras: [[f64; 4]; 4], dimensions: [u32; 3]) -> Self {
        let mut voxel_sizes = [0f32; 3];
        for (c, vs) in voxel_sizes.iter_mut().enumerate() {
            let n = (0..3)
                .map(|r| vox_to_ras[r][c] * vox_to_ras[r][c])
                .sum::<f64>();
            *vs = n.sqrt() as f32;
        }
        let voxel_order =
            crate::space::aff2axcodes(&vox_to_ras).unwrap_or_else(|| "RAS".to_string());
        SpatialHeader {
            vox_to_ras,
            dimensions,
            voxel_sizes,
            voxel_order,
        }
    }
}

/// A tractogram: streamlines as flat points plus offsets, with optional attached data.
///
/// Streamline `i` is `points[offsets[i] as usize..offsets[i + 1] as usize]`. `offsets` always
/// has one entry more than there are streamlines and starts at 0, so an empty tractogram has
/// `offsets == [0]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tractogram {
    /// RAS+ world coordinates in mm.
    pub points: Vec<[f32; 3]>,
    pub offsets: Vec<u64>,
    /// Per-point scalars, each with `points.len()` rows.
    pub point_data: Vec<DataArray>,
    /// Per-streamline properties, each with one row per streamline.
    pub streamline_data: Vec<DataArray>,
    /// Named lists of streamline indices (TRX groups).
    pub groups: Vec<(String, Vec<u32>)>,
    /// Per-group data (TRX `dpg/GROUP/NAME`): the group's name and one row of `columns` values.
    pub group_data: Vec<(String, DataArray)>,
    pub spatial: Option<SpatialHeader>,
    /// Free-text header keys in file order; a key may repeat.
    pub header: Vec<(String, String)>,
}

impl Default for Tractogram {
    fn default() -> Self {
        Tractogram::new()
    }
}

impl Tractogram {
    pub fn new() -> Self {
        Tractogram {
            points: Vec::new(),
            offsets: vec![0],
            point_data: Vec::new(),
            streamline_data: Vec::new(),
            groups: Vec::new(),
            group_data: Vec::new(),
            spatial: None,
            header: Vec::new(),
        }
    }

    pub fn n_streamlines(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    pub fn n_points(&self) -> usize {
        self.points.len()
    }

    /// The points of streamline `i`; empty if `i` is out of range.
    pub fn streamline(&self, i: usize) -> &[[f32; 3]] {
        match (self.offsets.get(i), self.offsets.get(i + 1)) {
            (Some(&a), Some(&b)) if a <= b && (b as usize) <= self.points.len() => {
                &self.points[a as usize..b as usize]
            }
            _ => &[],
        }
    }

    /// Appends one streamline (no attached data).
    pub fn push_streamline(&mut self, pts: &[[f32; 3]]) {
        self.points.extend_from_slice(pts);
        self.offsets.push(self.points.len() as u64);
    }

    /// The first value of a header key.
    pub fn header_value(&self, key: &str) -> Option<&str> {
        self.header
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Checks the invariants writers rely on; returns what is wrong.
    pub fn check(&self) -> Result<(), String> {
        if self.offsets.first() != Some(&0) {
            return Err("offsets must start at 0".into());
        }
        if self.offsets.windows(2).any(|w| w[0] > w[1]) {
            return Err("offsets must not decrease".into());
        }
        if self.offsets.last().copied() != Some(self.points.len() as u64) {
            return Err("the last offset must equal the number of points".into());
        }
        for a in &self.point_data {
            if a.columns == 0 || a.data.len() != a.columns * self.points.len() {
                return Err(format!(
                    "point data `{}` has {} values, expected {} x {}",
                    a.name,
                    a.data.len(),
                    self.points.len(),
                    a.columns
                ));
            }
        }
        for a in &self.streamline_data {
            if a.columns == 0 || a.data.len() != a.columns * self.n_streamlines() {
                return Err(format!(
                    "streamline data `{}` has {} values, expected {} x {}",
                    a.name,
                    a.data.len(),
                    self.n_streamlines(),
                    a.columns
                ));
            }
        }
        let n = self.n_streamlines() as u64;
        for (g, idx) in &self.groups {
            if idx.iter().any(|&i| i as u64 >= n) {
                return Err(format!("group `{g}` names a streamline past the end"));
            }
        }
        Ok(())
    }

    /// Appends another tractogram's streamlines and data (metadata of `other` is ignored;
    /// its data arrays must match `self`'s by position).
    pub(crate) fn append(&mut self, other: &Tractogram) {
        let base = self.points.len() as u64;
        let sbase = self.n_streamlines() as u32;
        self.points.extend_from_slice(&other.points);
        self.offsets
            .extend(other.offsets.iter().skip(1).map(|o| o + base));
        for (a, b) in self.point_data.iter_mut().zip(&other.point_data) {
            a.data.extend_from_slice(&b.data);
        }
        for (a, b) in self.streamline_data.iter_mut().zip(&other.streamline_data) {
            a.data.extend_from_slice(&b.data);
        }
        for (g, idx) in &other.groups {
            if let Some((_, mine)) = self.groups.iter_mut().find(|(n, _)| n == g) {
                mine.extend(idx.iter().map(|i| i + sbase));
            } else {
                self.groups
                    .push((g.clone(), idx.iter().map(|i| i + sbase).collect()));
            }
        }
    }

    /// Streamlines `a..b` as a new tractogram with only the data (no metadata, no groups).
    pub(crate) fn slice_streamlines(&self, a: usize, b: usize) -> Tractogram {
        let p0 = self.offsets[a] as usize;
        let p1 = self.offsets[b] as usize;
        Tractogram {
            points: self.points[p0..p1].to_vec(),
            offsets: self.offsets[a..=b].iter().map(|o| o - p0 as u64).collect(),
            point_data: self
                .point_data
                .iter()
                .map(|d| DataArray {
                    name: d.name.clone(),
                    columns: d.columns,
                    data: d.data[p0 * d.columns..p1 * d.columns].to_vec(),
                })
                .collect(),
            streamline_data: self
                .streamline_data
                .iter()
                .map(|d| DataArray {
                    name: d.name.clone(),
                    columns: d.columns,
                    data: d.data[a * d.columns..b * d.columns].to_vec(),
                })
                .collect(),
            groups: Vec::new(),
            group_data: Vec::new(),
            spatial: None,
            header: Vec::new(),
        }
    }
}
