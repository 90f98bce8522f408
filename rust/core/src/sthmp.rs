//! Spatio-temporal hierarchical matching pursuit features (ST-HMP, 001 §3.4, METHODS §6) and
//! the HMP baseline, over a window of frames of one tactile array.
//!
//! Every frame is cut into `p x p` neighbourhoods (one per element, edges replicated), each
//! coded by Batch-OMP over a dictionary of unit-norm atoms. Codes are then max-pooled with
//! their positive and negative parts apart ("signed"):
//! - ST-HMP: over a spatial pyramid (1x1, 2x2, 3x3: 14 cells) times a temporal pyramid
//!   (1, 2, 4, 8: 15 cells): `14 * 15 * atoms * 2` features (42,000 with 100 atoms, so 168,000
//!   for the papers' four arrays).
//! - HMP: over the spatial pyramid only, frame by frame, concatenated: `frames * 14 * atoms * 2`.

use crate::error::{Error, Result, check_finite};
use crate::sparse::batch_omp;

pub const SPATIAL_LEVELS: [usize; 3] = [1, 2, 3];
pub const TEMPORAL_LEVELS: [usize; 4] = [1, 2, 4, 8];

/// Cells of the spatial pyramid (14) and of the temporal one (15).
pub fn pyramid_cells() -> (usize, usize) {
    (
        SPATIAL_LEVELS.iter().map(|l| l * l).sum(),
        TEMPORAL_LEVELS.iter().sum(),
    )
}

/// The shape of a window of frames of one tactile array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArrayShape {
    pub frames: usize,
    pub height: usize,
    pub width: usize,
}

/// The sparse codes of every element's neighbourhood in every frame: `frames*height*width x atoms`.
fn codes(
    window: &[f64],
    shape: ArrayShape,
    dictionary: &[f64],
    atoms: usize,
    patch: usize,
    sparsity: usize,
) -> Result<Vec<f64>> {
    let ArrayShape {
        frames,
        height,
        width,
    } = shape;
    if frames == 0 || height == 0 || width == 0 {
        return Err(Error::Empty {
            name: "window".into(),
            what: "the tactile window".into(),
        });
    }
    if window.len() != frames * height * width {
        return Err(Error::shape(
            "window",
            format!("{frames} x {height} x {width} values"),
            window.len(),
        ));
    }
    check_finite("window", window, height * width, 0)?;
    if patch.is_multiple_of(2) {
        return Err(Error::invalid(
            "patch",
            patch,
            "must be odd (a centred neighbourhood)",
        ));
    }
    let f = patch * patch;
    if dictionary.len() != atoms * f {
        return Err(Error::shape(
            "dictionary",
            format!("{atoms} atoms of {f} values ({patch} x {patch} neighbourhoods)"),
            dictionary.len(),
        ));
    }
    let r = (patch / 2) as isize;
    let mut patches = Vec::with_capacity(frames * height * width * f);
    for t in 0..frames {
        let frame = &window[t * height * width..(t + 1) * height * width];
        for i in 0..height as isize {
            for j in 0..width as isize {
                for di in -r..=r {
                    for dj in -r..=r {
                        let ii = (i + di).clamp(0, height as isize - 1) as usize;
                        let jj = (j + dj).clamp(0, width as isize - 1) as usize;
                        patches.push(frame[ii * width + jj]);
                    }
                }
            }
        }
    }
    batch_omp(
        &patches,
        frames * height * width,
        dictionary,
        atoms,
        f,
        sparsity,
    )
}

/// The `[start, end)` ranges that split `len` into `parts` near-equal pieces (at least one
/// element each, so a pyramid finer than the data repeats elements rather than leaving cells
/// empty).
fn splits(len: usize, parts: usize) -> Vec<(usize, usize)> {
    (0..parts)
        .map(|c| {
            let start = c * len / parts;
            let end = ((c + 1) * len / parts).max(start + 1).min(len);
            (start.min(len - 1), end)
        })
        .collect()
}

/// Signed max pooling of `codes` over frames `t0..t1`, rows `i0..i1`, columns `j0..j1`,
/// appended to `out` as `atoms` positive maxima, then `atoms` negative ones.
#[allow(clippy::too_many_arguments)]
fn pool(
    codes: &[f64],
    shape: ArrayShape,
    atoms: usize,
    (t0, t1): (usize, usize),
    (i0, i1): (usize, usize),
    (j0, j1): (usize, usize),
    out: &mut Vec<f64>,
) {
    let base = out.len();
    out.resize(base + 2 * atoms, 0.0);
    for t in t0..t1 {
        for i in i0..i1 {
            for j in j0..j1 {
                let row = (t * shape.height + i) * shape.width + j;
                for (a, &c) in codes[row * atoms..(row + 1) * atoms].iter().enumerate() {
                    if c > out[base + a] {
                        out[base + a] = c;
                    } else if -c > out[base + atoms + a] {
                        out[base + atoms + a] = -c;
                    }
                }
            }
        }
    }
}

fn spatial_cells(shape: ArrayShape) -> Vec<((usize, usize), (usize, usize))> {
    SPATIAL_LEVELS
        .iter()
        .flat_map(|&l| {
            let rows = splits(shape.height, l);
            let cols = splits(shape.width, l);
            rows.into_iter()
                .flat_map(move |r| cols.clone().into_iter().map(move |c| (r, c)))
        })
        .collect()
}

/// ST-HMP features of one window (row-major `frames x height x width`).
pub fn st_hmp(
    window: &[f64],
    shape: ArrayShape,
    dictionary: &[f64],
    atoms: usize,
    patch: usize,
    sparsity: usize,
) -> Result<Vec<f64>> {
    let codes = codes(window, shape, dictionary, atoms, patch, sparsity)?;
    let (sc, tc) = pyramid_cells();
    let mut out = Vec::with_capacity(sc * tc * 2 * atoms);
    let cells = spatial_cells(shape);
    for &level in &TEMPORAL_LEVELS {
        for span in splits(shape.frames, level) {
            for &(rows, cols) in &cells {
                pool(&codes, shape, atoms, span, rows, cols, &mut out);
            }
        }
    }
    Ok(out)
}

/// HMP features (the baseline): spatial pyramid pooling per frame, frames concatenated.
pub fn hmp(
    window: &[f64],
    shape: ArrayShape,
    dictionary: &[f64],
    atoms: usize,
    patch: usize,
    sparsity: usize,
) -> Result<Vec<f64>> {
    let codes = codes(window, shape, dictionary, atoms, patch, sparsity)?;
    let cells = spatial_cells(shape);
    let mut out = Vec::with_capacity(shape.frames * cells.len() * 2 * atoms);
    for t in 0..shape.frames {
        for &(rows, cols) in &cells {
            pool(&codes, shape, atoms, (t, t + 1), rows, cols, &mut out);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity_dictionary(f: usize) -> Vec<f64> {
        let mut d = vec![0.0; f * f];
        for i in 0..f {
            d[i * f + i] = 1.0;
        }
        d
    }

    #[test]
    fn sizes_and_signed_pooling() {
        let shape = ArrayShape {
            frames: 16,
            height: 7,
            width: 3,
        };
        let mut window = vec![0.0; 16 * 21];
        window[5 * 21 + 10] = 2.0; // one press in frame 5, row 3, column 1
        window[12 * 21] = -1.0; // one release in frame 12, row 0, column 0
        let dict = identity_dictionary(9);
        let f = st_hmp(&window, shape, &dict, 9, 3, 1).unwrap();
        assert_eq!(f.len(), 14 * 15 * 9 * 2);
        // The first cell (whole window, whole array): positive max 2, negative max 1.
        assert_eq!(f[..9].iter().cloned().fold(0.0, f64::max), 2.0);
        assert_eq!(f[9..18].iter().cloned().fold(0.0, f64::max), 1.0);
        let h = hmp(&window, shape, &dict, 9, 3, 1).unwrap();
        assert_eq!(h.len(), 16 * 14 * 9 * 2);
        assert!(matches!(
            st_hmp(&window, shape, &dict, 9, 2, 1),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            st_hmp(&window[1..], shape, &dict, 9, 3, 1),
            Err(Error::Shape { .. })
        ));
    }

    #[test]
    fn splits_cover_the_range() {
        assert_eq!(splits(7, 3), vec![(0, 2), (2, 4), (4, 7)]);
        assert_eq!(splits(3, 3), vec![(0, 1), (1, 2), (2, 3)]);
        assert_eq!(splits(2, 3), vec![(0, 1), (0, 1), (1, 2)]);
    }
}
