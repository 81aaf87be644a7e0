//! Bind-group layouts as data: each kernel declares its bindings as a `const` list of
//! [`BindingKind`]s (binding `i` is the list's `i`-th entry, as in the shader's `@binding(i)`), and
//! [`bind_group_layout`] turns any such list into a `wgpu::BindGroupLayout` visible to compute
//! shaders.

/// What a compute shader binds at one slot of a bind group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// A uniform buffer (`var<uniform>`), e.g. a kernel's parameter block.
    Uniform,
    /// A storage buffer the shader only reads (`var<storage, read>`).
    StorageRead,
    /// A storage buffer the shader reads and writes (`var<storage, read_write>`, atomics included).
    StorageReadWrite,
    /// A single-sampled texture (`texture_2d<u32>` and the like).
    Texture {
        /// What its texels read as (`Uint` for `texture_2d<u32>`).
        sample_type: wgpu::TextureSampleType,
        /// Its dimension (`D2` for `texture_2d`).
        view_dimension: wgpu::TextureViewDimension,
    },
    /// A sampler (`sampler`), e.g. for `textureGather`.
    Sampler(wgpu::SamplerBindingType),
}

impl BindingKind {
    /// The binding type wgpu expects for this kind (no dynamic offsets, no minimum size).
    pub const fn binding_type(self) -> wgpu::BindingType {
        match self {
            BindingKind::Uniform => buffer(wgpu::BufferBindingType::Uniform),
            BindingKind::StorageRead => {
                buffer(wgpu::BufferBindingType::Storage { read_only: true })
            }
            BindingKind::StorageReadWrite => {
                buffer(wgpu::BufferBindingType::Storage { read_only: false })
            }
            BindingKind::Texture {
                sample_type,
                view_dimension,
            } => wgpu::BindingType::Texture {
                sample_type,
                view_dimension,
                multisampled: false,
            },
            BindingKind::Sampler(ty) => wgpu::BindingType::Sampler(ty),
        }
    }
}

/// A buffer binding of type `ty` without dynamic offsets or a minimum size.
const fn buffer(ty: wgpu::BufferBindingType) -> wgpu::BindingType {
    wgpu::BindingType::Buffer {
        ty,
        has_dynamic_offset: false,
        min_binding_size: None,
    }
}

/// The layout entries for `kinds`: binding `i` is `kinds[i]`, visible to compute shaders.
pub fn layout_entries(kinds: &[BindingKind]) -> Vec<wgpu::BindGroupLayoutEntry> {
    (0u32..)
        .zip(kinds)
        .map(|(binding, kind)| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: kind.binding_type(),
            count: None,
        })
        .collect()
}

/// Creates the compute bind-group layout whose binding `i` is `kinds[i]`.
pub fn bind_group_layout(
    device: &wgpu::Device,
    label: &str,
    kinds: &[BindingKind],
) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &layout_entries(kinds),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bindings_are_numbered_in_order_and_compute_only() {
        let kinds = [
            BindingKind::Uniform,
            BindingKind::StorageRead,
            BindingKind::StorageReadWrite,
            BindingKind::Texture {
                sample_type: wgpu::TextureSampleType::Uint,
                view_dimension: wgpu::TextureViewDimension::D2,
            },
            BindingKind::Sampler(wgpu::SamplerBindingType::NonFiltering),
        ];
        let entries = layout_entries(&kinds);
        assert_eq!(entries.len(), kinds.len());
        for (i, (e, k)) in entries.iter().zip(&kinds).enumerate() {
            assert_eq!(e.binding, i as u32);
            assert_eq!(e.visibility, wgpu::ShaderStages::COMPUTE);
            assert_eq!(e.ty, k.binding_type());
            assert_eq!(e.count, None);
        }
        assert_eq!(
            entries[1].ty,
            wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: true },
                has_dynamic_offset: false,
                min_binding_size: None,
            }
        );
    }
}
