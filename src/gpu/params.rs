//! Typed kernel parameters: each shader family's `struct Params` (and any other host-written struct)
//! has a `#[repr(C)]` Pod mirror in Rust, declared with [`kernel_params!`], whose field names and
//! offsets `tests/integration/shaders.rs` checks against the WGSL struct of every kernel variant (naga reflection).
//! Binding indices are named the same way ([`kernel_bindings!`]).

/// Scalar types a mirrored field may have, as WGSL spells them.
pub trait WgslScalar {
    const WGSL: &'static str;
}

impl WgslScalar for u32 {
    const WGSL: &'static str = "u32";
}

impl WgslScalar for f32 {
    const WGSL: &'static str = "f32";
}

/// One field of a mirrored struct.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub offset: usize,
    pub wgsl: &'static str,
}

/// The layout of a Rust struct that mirrors the WGSL struct `wgsl` of a shader family.
#[derive(Clone, Copy, Debug)]
pub struct StructLayout {
    pub wgsl: &'static str,
    pub size: usize,
    pub fields: &'static [Field],
}

/// A kernel family's host-side contract: its mirrored structs and its named bindings.
#[derive(Clone, Copy, Debug)]
pub struct FamilyLayout {
    pub family: &'static str,
    pub structs: &'static [StructLayout],
    /// (WGSL variable name, binding index) of every storage binding; 0 is always the `Params` uniform.
    pub bindings: &'static [(&'static str, u32)],
}

/// A parameter block bound as the uniform at binding 0 of a kernel of `FAMILY`.
pub trait KernelParams: bytemuck::Pod {
    const FAMILY: &'static str;
    const LAYOUT: StructLayout;
}

/// Declares a `#[repr(C)]` Pod struct mirroring WGSL struct `$wgsl` of shader family `$family`, with
/// its field layout (`std::mem::offset_of!`) for the reflection test.
#[macro_export]
macro_rules! kernel_params {
    ($(#[$m:meta])* $vis:vis struct $name:ident mirrors $family:literal :: $wgsl:ident {
        $($(#[$fm:meta])* $field:ident : $ty:ty),* $(,)?
    }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name {
            $($(#[$fm])* pub $field: $ty),*
        }

        impl $crate::gpu::KernelParams for $name {
            const FAMILY: &'static str = $family;
            const LAYOUT: $crate::gpu::StructLayout = $crate::gpu::StructLayout {
                wgsl: stringify!($wgsl),
                size: std::mem::size_of::<$name>(),
                fields: &[$($crate::gpu::Field {
                    name: stringify!($field),
                    offset: std::mem::offset_of!($name, $field),
                    wgsl: <$ty as $crate::gpu::WgslScalar>::WGSL,
                }),*],
            };
        }
    };
}

/// Declares `pub const NAME: u32 = index;` per binding and `ALL`, the (lower-case WGSL name, index)
/// list the reflection test checks.
#[macro_export]
macro_rules! kernel_bindings {
    ($($(#[$m:meta])* $name:ident = $index:literal => $wgsl:ident),* $(,)?) => {
        $($(#[$m])* pub const $name: u32 = $index;)*
        /// Every binding as (WGSL variable, index).
        pub const ALL: &[(&str, u32)] = &[$((stringify!($wgsl), $index)),*];
    };
}
