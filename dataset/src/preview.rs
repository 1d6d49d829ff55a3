//! Contact sheets: one episode's pictures tiled as a grid, views down, phases across.

use crate::error::{DatasetError, Result};
use crate::frame::FrameRow;
use crate::image::{decode_png, encode_png};

/// Pixels between tiles.
const GAP: u32 = 2;

/// Tiles the rows of one episode into a PNG: row `v` shows view `v`, column `p` phase `p`.
/// Missing (view, phase) tiles stay dark grey; gaps are white.
pub fn contact_sheet(rows: &[FrameRow], num_views: u16, num_phases: u16) -> Result<Vec<u8>> {
    let first = rows
        .first()
        .ok_or_else(|| DatasetError::invalid("contact sheet", "no frames"))?;
    let (w, h) = (first.width, first.height);
    let mut tiles = Vec::with_capacity(rows.len());
    for r in rows {
        let pixels = decode_png(&r.png, w, h).map_err(|message| DatasetError::Image {
            location: format!("{}", r.key()),
            message,
        })?;
        tiles.push((r.view, r.phase, pixels));
    }
    contact_sheet_rgb(&tiles, w, h, num_views, num_phases)
}

/// Tiles decoded `[h, w, 3]` pictures, each tagged (view, phase), into a PNG contact sheet.
pub fn contact_sheet_rgb(
    tiles: &[(u16, u16, Vec<u8>)],
    w: u32,
    h: u32,
    num_views: u16,
    num_phases: u16,
) -> Result<Vec<u8>> {
    let cols = u32::from(num_phases);
    let grid_rows = u32::from(num_views);
    let sheet_w = cols * w + (cols + 1) * GAP;
    let sheet_h = grid_rows * h + (grid_rows + 1) * GAP;
    let mut sheet = vec![255u8; (sheet_w * sheet_h * 3) as usize];
    for v in 0..grid_rows {
        for p in 0..cols {
            let tile = tiles
                .iter()
                .find(|(view, phase, _)| u32::from(*view) == v && u32::from(*phase) == p)
                .map(|(_, _, pixels)| pixels);
            let (x0, y0) = (GAP + p * (w + GAP), GAP + v * (h + GAP));
            for y in 0..h {
                let dst = (((y0 + y) * sheet_w + x0) * 3) as usize;
                let line = &mut sheet[dst..dst + (w * 3) as usize];
                match tile {
                    Some(pixels) => {
                        let src = (y * w * 3) as usize;
                        line.copy_from_slice(&pixels[src..src + (w * 3) as usize]);
                    }
                    None => line.fill(64),
                }
            }
        }
    }
    encode_png(&sheet, sheet_w, sheet_h).map_err(|e| DatasetError::invalid("contact sheet", e))
}
