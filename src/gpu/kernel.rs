//! One compiled stage: its pipeline, and the bind group layout read from the
//! shader itself (naga's reflection of its `@group(0)` variables), so that
//! a dispatch can check what it binds by name and kind before the driver
//! sees it.
//!
//! A stage with several phases has one entry point per phase (no `phase`
//! switch inside one `main`: each phase's registers are its own).
//!
//! Every `var<uniform>` is bound with a dynamic offset into the recorder's
//! uniform ring ([`super::recorder`]): the values change from dispatch to
//! dispatch, the bind group does not, so a pooled set of buffers needs one
//! bind group per stage for the whole batch.

use crate::error::{Error, Result};

/// What a binding of a stage holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BindingKind {
    /// A uniform block of this many bytes, bound at a dynamic offset.
    Uniform {
        /// The block's size in bytes.
        size: u64,
    },
    /// A storage buffer.
    Storage {
        /// Whether the shader only reads it.
        read_only: bool,
    },
}

/// One `@group(0) @binding(i)` variable of a stage, in binding order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct BindingInfo {
    /// The variable's name in the WGSL (what [`super::recorder::Bind`]
    /// names must equal).
    pub(crate) name: String,
    /// What it holds.
    pub(crate) kind: BindingKind,
}

/// One entry point of a compute stage: its pipeline and the stage's bind
/// group 0 layout (shared by the stage's entry points, so one bind group
/// serves every phase).
pub(crate) struct Kernel {
    /// The stage's name (`shaders/<name>.wgsl`).
    pub(crate) name: &'static str,
    /// The entry point: one per phase of a multi-phase stage.
    pub(crate) entry: &'static str,
    pub(crate) pipeline: wgpu::ComputePipeline,
    pub(crate) layout: wgpu::BindGroupLayout,
    /// The bindings 0, 1, ... of group 0 (no gaps).
    pub(crate) bindings: Vec<BindingInfo>,
}

impl Kernel {
    /// Compiles `source` with a layout made from its own declarations, one
    /// pipeline per entry point of `entries`, in order.
    pub(crate) fn stage<const N: usize>(
        device: &wgpu::Device,
        name: &'static str,
        source: &'static str,
        entries: [&'static str; N],
    ) -> Result<[Kernel; N]> {
        let bindings = reflect(name, source)?;
        let layout_entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match b.kind {
                    BindingKind::Uniform { size } => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: true,
                        min_binding_size: wgpu::BufferSize::new(size),
                    },
                    BindingKind::Storage { read_only } => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                },
                count: None,
            })
            .collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(name),
            entries: &layout_entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(name),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(name),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        Ok(entries.map(|entry| Kernel {
            name,
            entry,
            pipeline: device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            }),
            layout: layout.clone(),
            bindings: bindings.clone(),
        }))
    }
}

/// The `@group(0)` bindings of `source`, in binding order: uniforms with
/// their block size, storage buffers with their access.
pub(crate) fn reflect(name: &str, source: &str) -> Result<Vec<BindingInfo>> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| Error::Gpu(format!("{name}: {}", e.emit_to_string(source))))?;
    let mut found: Vec<(u32, BindingInfo)> = Vec::new();
    for (_, var) in module.global_variables.iter() {
        let Some(binding) = &var.binding else {
            continue;
        };
        if binding.group != 0 {
            return Err(Error::Gpu(format!(
                "{name}: only bind group 0 is supported (binding in group {})",
                binding.group
            )));
        }
        let kind = match var.space {
            naga::AddressSpace::Uniform => BindingKind::Uniform {
                size: u64::from(module.types[var.ty].inner.size(module.to_ctx())),
            },
            naga::AddressSpace::Storage { access } => BindingKind::Storage {
                read_only: !access.contains(naga::StorageAccess::STORE),
            },
            other => {
                return Err(Error::Gpu(format!(
                    "{name}: binding {} is in address space {other:?}, not a buffer",
                    binding.binding
                )));
            }
        };
        let var_name = var.name.clone().unwrap_or_default();
        found.push((
            binding.binding,
            BindingInfo {
                name: var_name,
                kind,
            },
        ));
    }
    found.sort_by_key(|(i, _)| *i);
    if found.iter().enumerate().any(|(k, (i, _))| *i != k as u32) {
        return Err(Error::Gpu(format!(
            "{name}: bindings must be numbered 0, 1, ... without gaps"
        )));
    }
    Ok(found.into_iter().map(|(_, b)| b).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_read_from_the_shader() {
        let b = reflect("range_match", crate::gpu::shaders::RANGE_MATCH).unwrap();
        let names: Vec<&str> = b.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "levels", "d", "samples", "start", "feat", "counts", "status"
            ]
        );
        let kinds: Vec<BindingKind> = b.iter().map(|b| b.kind).collect();
        assert_eq!(
            kinds,
            [
                // One GridParams (32 bytes) per grid level.
                BindingKind::Uniform {
                    size: 32 * crate::gpu::feature_grid::MAX_LEVELS as u64
                },
                BindingKind::Uniform { size: 16 },
                BindingKind::Storage { read_only: true },
                BindingKind::Storage { read_only: true },
                BindingKind::Storage { read_only: true },
                BindingKind::Storage { read_only: false },
                BindingKind::Storage { read_only: false },
            ]
        );
        // Atomic arrays are written.
        let g = reflect("grid_count", crate::gpu::shaders::GRID_COUNT).unwrap();
        assert_eq!(g[8].name, "flags");
        assert_eq!(g[8].kind, BindingKind::Storage { read_only: false });
        assert_eq!(g[0].kind, BindingKind::Uniform { size: 48 });
        // The host's entry points are the shaders' compute entry points.
        use crate::gpu::shaders::*;
        for (source, entries) in [
            (FEATURE_GRID, &FEATURE_GRID_ENTRIES[..]),
            (RANGE_MATCH, &MAIN[..]),
            (VOTE, &MAIN[..]),
            (GRID_COUNT, &GRID_COUNT_ENTRIES[..]),
            (COMPACT, &COMPACT_ENTRIES[..]),
            (PREFIX_SUM, &PREFIX_SUM_ENTRIES[..]),
        ] {
            let module = naga::front::wgsl::parse_str(source).unwrap();
            let mut found: Vec<&str> = module
                .entry_points
                .iter()
                .map(|e| e.name.as_str())
                .collect();
            let mut want = entries.to_vec();
            found.sort_unstable();
            want.sort_unstable();
            assert_eq!(found, want);
        }
        // Gaps in the numbering are refused.
        let gap = "@group(0) @binding(1) var<storage, read> a: array<u32>;\n\
                   @compute @workgroup_size(1) fn main() { _ = a[0]; }";
        assert!(reflect("gap", gap).is_err());
    }
}
