//! Reading rendered images back: the copies into the readback buffer, the blocking map and
//! the tiles cut out as RGB.

use super::{RenderError, Renderer};

impl Renderer {
    /// Copies the atlas to the readback buffer, submits `encoder`, waits, and cuts the first
    /// `n` tiles out as RGB images.
    pub(super) fn read_back_atlas(
        &self,
        mut encoder: wgpu::CommandEncoder,
        n: u32,
        (cols, rows): (u32, u32),
    ) -> Result<Vec<Vec<u8>>, RenderError> {
        let targets = self.atlas.as_ref().expect("ensured");
        let source = targets
            .resolve
            .as_ref()
            .map_or(&targets.color_texture, |(t, _)| t);
        let (atlas_w, atlas_h) = (cols * self.width, rows * self.height);
        encode_texture_copy(
            &mut encoder,
            source,
            &targets.readback,
            targets.padded_row,
            0,
            [atlas_w, atlas_h],
        );
        self.queue.submit([encoder.finish()]);
        let slice = targets
            .readback
            .slice(..u64::from(targets.padded_row) * u64::from(atlas_h));
        self.map_blocking(&slice)?;
        let mut images = Vec::with_capacity(n as usize);
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| RenderError::Render(e.to_string()))?;
            let row_bytes = targets.padded_row as usize;
            for s in 0..n {
                let (x0, y0) = ((s % cols) * self.width, (s / cols) * self.height);
                images.push(self.tile_rgb(
                    &data,
                    y0 as usize * row_bytes + x0 as usize * 4,
                    row_bytes,
                ));
            }
        }
        targets.readback.unmap();
        Ok(images)
    }

    /// Records the copy of the rendered (resolved) image into slot `s` of the readback buffer.
    pub(super) fn encode_copy(&self, encoder: &mut wgpu::CommandEncoder, s: u32) {
        let targets = self.targets.as_ref().expect("ensured");
        let source = targets
            .resolve
            .as_ref()
            .map_or(&targets.color_texture, |(t, _)| t);
        encode_texture_copy(
            encoder,
            source,
            &targets.readback,
            targets.padded_row,
            u64::from(s) * u64::from(targets.padded_row) * u64::from(self.height),
            [self.width, self.height],
        );
    }

    /// Maps `slice` for reading and waits until it is.
    fn map_blocking(&self, slice: &wgpu::BufferSlice<'_>) -> Result<(), RenderError> {
        let (sender, receiver) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = sender.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Render(e.to_string()))?;
        receiver
            .recv()
            .map_err(|e| RenderError::Render(e.to_string()))?
            .map_err(|e| RenderError::Render(e.to_string()))
    }

    /// One `[height, width, 3]` RGB image cut out of mapped RGBA rows `row_bytes` apart, its
    /// top-left pixel at byte `first`.
    fn tile_rgb(&self, data: &[u8], first: usize, row_bytes: usize) -> Vec<u8> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            let start = first + y * row_bytes;
            for px in data[start..start + w * 4].chunks_exact(4) {
                rgb.extend_from_slice(&px[..3]);
            }
        }
        rgb
    }

    /// Submits `encoder`, waits, and cuts the first `n` images out of the readback buffer as
    /// RGB.
    pub(super) fn read_back(
        &self,
        encoder: wgpu::CommandEncoder,
        n: u32,
    ) -> Result<Vec<Vec<u8>>, RenderError> {
        let targets = self.targets.as_ref().expect("ensured");
        self.queue.submit([encoder.finish()]);
        let image_bytes = u64::from(targets.padded_row) * u64::from(self.height);
        let slice = targets.readback.slice(..image_bytes * u64::from(n));
        self.map_blocking(&slice)?;
        let mut images = Vec::with_capacity(n as usize);
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| RenderError::Render(e.to_string()))?;
            let row_bytes = targets.padded_row as usize;
            let image_bytes = usize::try_from(image_bytes).expect("a mapped buffer fits in memory");
            for s in 0..n as usize {
                images.push(self.tile_rgb(&data, s * image_bytes, row_bytes));
            }
        }
        targets.readback.unmap();
        Ok(images)
    }
}

/// Records the copy of `source`'s top-left `width`x`height` texels into `readback` from byte
/// `offset`, rows `padded_row` bytes apart: how both render paths read their images back.
fn encode_texture_copy(
    encoder: &mut wgpu::CommandEncoder,
    source: &wgpu::Texture,
    readback: &wgpu::Buffer,
    padded_row: u32,
    offset: u64,
    [width, height]: [u32; 2],
) {
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture: source,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        wgpu::TexelCopyBufferInfo {
            buffer: readback,
            layout: wgpu::TexelCopyBufferLayout {
                offset,
                bytes_per_row: Some(padded_row),
                rows_per_image: Some(height),
            },
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
}
