//! The weights blob: the parameters of one description, versioned,
//! little-endian, aligned, CRC-checked per entry and as a whole, and bound
//! to its description by [`Arch::hash`]. It is read in place (zero-copy,
//! e.g. from flash).
//!
//! ```text
//! offset  size  field
//!      0     8  magic "ORBPBLOB"
//!      8     2  version (1)
//!     10     2  header length (48)
//!     12     4  entry count
//!     16     8  architecture hash
//!     24     4  table offset (48)
//!     28     4  payload offset (table end rounded up to 16)
//!     32     4  payload length
//!     36     4  total length (including the trailing CRC)
//!     40     4  reserved (0)
//!     44     4  CRC-32 of bytes 0..44
//!     48  16*n  entry table: layer u16, role u8, dtype u8, offset u32
//!               (from the blob's start, a multiple of 16), element count
//!               u32, CRC-32 of the entry's bytes u32
//!      …        payload: entries in table order, each 16-aligned, padding 0
//!    end-4   4  CRC-32 of every byte before it
//! ```
//!
//! The entries a description needs, and their order, come from
//! [`expected_entries`]: the one definition both the exporter and the
//! validator use. CRCs are CRC-32/ISO-HDLC (zlib's `crc32`).

use core::fmt;

use super::arch::{Arch, MAX_LAYERS, Op};

/// First eight bytes of every blob.
pub const MAGIC: [u8; 8] = *b"ORBPBLOB";
/// The format version this build reads and writes.
pub const VERSION: u16 = 1;
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 48;
/// Bytes of one table entry.
pub const ENTRY_LEN: usize = 16;
/// Alignment of every payload entry.
pub const PAYLOAD_ALIGN: usize = 16;
/// The `layer` of entries that belong to the whole network (tensor
/// quantisation) rather than to one layer.
pub const NETWORK_LAYER: u16 = u16::MAX;
/// Most entries of one blob.
pub const MAX_ENTRIES: usize = 4 * MAX_LAYERS + 2;

/// CRC of entries, header and the whole blob.
pub const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// What an entry holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum Role {
    /// Weights, int8 (OHWI; per-channel symmetric).
    Weights = 1,
    /// Bias per output channel, int32.
    Bias = 2,
    /// Requantisation multiplier per output channel, int32 (Q0.31).
    Multiplier = 3,
    /// Requantisation shift per output channel, int32.
    Shift = 4,
    /// Operator scalars, int32 (see [`expected_entries`]).
    Params = 5,
    /// An int8 table: a 256-entry lookup table (activations), or an
    /// implicit query's offset codes.
    Table = 6,
    /// Scale of every tensor of the description, f32.
    Scales = 7,
    /// Zero point of every tensor of the description, int32.
    ZeroPoints = 8,
}

impl Role {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => Self::Weights,
            2 => Self::Bias,
            3 => Self::Multiplier,
            4 => Self::Shift,
            5 => Self::Params,
            6 => Self::Table,
            7 => Self::Scales,
            8 => Self::ZeroPoints,
            _ => return None,
        })
    }
}

/// Element type of an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum DType {
    /// `i8`.
    I8 = 1,
    /// `i32`, little-endian.
    I32 = 2,
    /// `f32`, little-endian IEEE 754.
    F32 = 3,
}

impl DType {
    /// Bytes per element.
    #[must_use]
    pub const fn size(self) -> usize {
        match self {
            Self::I8 => 1,
            Self::I32 | Self::F32 => 4,
        }
    }
}

/// One entry a description expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EntrySpec {
    /// Layer index, or [`NETWORK_LAYER`].
    pub layer: u16,
    /// What it holds.
    pub role: Role,
    /// Element type.
    pub dtype: DType,
    /// Element count.
    pub count: u32,
}

/// Length of the `Params` entry of an ECA layer: `[bias, conv multiplier,
/// conv shift, conv output zero point, scale multiplier, scale shift, 0, 0]`.
pub const ECA_PARAMS: usize = 8;
/// Length of the `Params` entry of an add layer: `[input1 multiplier,
/// input1 shift, input2 multiplier, input2 shift, left shift, output
/// multiplier, output shift, 0]`.
pub const ADD_PARAMS: usize = 8;

/// Operator scalars at the end of an scSE layer's `Params` entry:
/// `[squeezed zero point, channel logits zero point, channel gate zero
/// point, channel product (m, s), channel product zero point, spatial
/// logits zero point, spatial gate zero point, spatial product (m, s),
/// spatial product zero point, add input1 (m, s), add input2 (m, s), add
/// left shift, add output (m, s), 0, 0]`.
pub const SCSE_SCALARS: usize = 20;

/// The entries `arch` needs, in blob order, written into `out`; returns how
/// many. First the network's tensor scales and zero points, then per layer:
///
/// | operator | entries |
/// |---|---|
/// | conv, transposed conv, fully connected | weights i8, bias i32, multiplier i32, shift i32 (one per output channel) |
/// | ECA | weights i8 (`k` taps), params i32 ([`ECA_PARAMS`]), table i8 (sigmoid, 256) |
/// | add | params i32 ([`ADD_PARAMS`]) |
/// | concat | params i32: (multiplier, shift) per input |
/// | sigmoid | table i8 (256) |
/// | max pool, bilinear resize | none |
/// | scSE (`r = c / reduction`) | weights i8 (squeeze `[r, c]`, excite `[c, r]`, spatial `[1, c]`, each OHWI), params i32 (bias, multiplier, shift of the squeeze's `r` channels, then of the excite's `c`, then of the spatial one; then [`SCSE_SCALARS`]), table i8 (channel sigmoid, spatial sigmoid: 512) |
/// | implicit query (output `[1, H', W', _]`, `E` codes per offset) | params i32 (latent requantisation (m, s), then the two input rows of each of the `H'` output rows, then the two columns of each of the `W'` columns), table i8 (row codes, `2·H'·E`), table i8 (column codes, `2·W'·E`) |
pub fn expected_entries(arch: &Arch, out: &mut [EntrySpec; MAX_ENTRIES]) -> usize {
    let mut n = 0;
    let mut push = |e: EntrySpec| {
        if let Some(slot) = out.get_mut(n) {
            *slot = e;
            n += 1;
        }
    };
    let tensors = arch.tensor_count() as u32;
    let net = |role, dtype, count| EntrySpec { layer: NETWORK_LAYER, role, dtype, count };
    push(net(Role::Scales, DType::F32, tensors));
    push(net(Role::ZeroPoints, DType::I32, tensors));
    for (i, l) in arch.layers().iter().enumerate() {
        let layer = i as u16;
        let e = |role, dtype, count: usize| EntrySpec { layer, role, dtype, count: count as u32 };
        let x = arch.shape(l.inputs().first().copied().unwrap_or(0));
        let y = arch.shape(l.output);
        match l.op {
            Op::Conv2d { kernel, .. } | Op::TransposeConv2d { kernel, .. } => {
                let k = usize::from(kernel);
                push(e(Role::Weights, DType::I8, y.c * k * k * x.c));
                push(e(Role::Bias, DType::I32, y.c));
                push(e(Role::Multiplier, DType::I32, y.c));
                push(e(Role::Shift, DType::I32, y.c));
            }
            Op::FullyConnected { .. } => {
                push(e(Role::Weights, DType::I8, y.c * x.h * x.w * x.c));
                push(e(Role::Bias, DType::I32, y.c));
                push(e(Role::Multiplier, DType::I32, y.c));
                push(e(Role::Shift, DType::I32, y.c));
            }
            Op::Eca { kernel } => {
                push(e(Role::Weights, DType::I8, usize::from(kernel)));
                push(e(Role::Params, DType::I32, ECA_PARAMS));
                push(e(Role::Table, DType::I8, 256));
            }
            Op::Add { .. } => push(e(Role::Params, DType::I32, ADD_PARAMS)),
            Op::Concat => push(e(Role::Params, DType::I32, 2 * l.inputs().len())),
            Op::Sigmoid => push(e(Role::Table, DType::I8, 256)),
            Op::MaxPool { .. } | Op::ResizeBilinear { .. } => {}
            Op::Scse { reduction } => {
                let r = y.c / usize::from(reduction).max(1);
                push(e(Role::Weights, DType::I8, 2 * r * y.c + y.c));
                push(e(Role::Params, DType::I32, 3 * r + 3 * y.c + 3 + SCSE_SCALARS));
                push(e(Role::Table, DType::I8, 512));
            }
            Op::ImplicitQuery { frequencies, .. } => {
                let codes = crate::kernels::reference::implicit::encoding_len(usize::from(frequencies));
                push(e(Role::Params, DType::I32, 2 + 2 * y.h + 2 * y.w));
                push(e(Role::Table, DType::I8, 2 * y.h * codes));
                push(e(Role::Table, DType::I8, 2 * y.w * codes));
            }
        }
    }
    n
}

/// Why a blob was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ModelError {
    /// Shorter than its header or its stated length, or longer than stated.
    Length,
    /// Not a blob: wrong magic.
    Magic,
    /// A format version this build does not read.
    Version,
    /// The header's CRC does not match.
    HeaderCrc,
    /// The whole-blob CRC does not match.
    BlobCrc,
    /// The blob was exported for another architecture.
    ArchHash,
    /// The description itself is malformed.
    Arch,
    /// The entry table does not list what the description needs.
    Table,
    /// An entry lies outside the payload, overlaps another, or is
    /// misaligned.
    Layout,
    /// An entry's CRC does not match.
    EntryCrc,
    /// A parameter is out of range (zero point, scale, shift...).
    Parameter,
    /// The blob is not 4-byte aligned in memory (needed to read its int32
    /// entries in place).
    Misaligned,
    /// The arena is smaller than the plan needs.
    Arena,
    /// The input has the wrong length.
    Input,
    /// A kernel refused its parameters (found by the validation run).
    Kernel(crate::KernelError),
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Length => f.write_str("blob length does not match its header"),
            Self::Magic => f.write_str("not an orbpose weights blob (bad magic)"),
            Self::Version => f.write_str("unsupported blob version"),
            Self::HeaderCrc => f.write_str("header CRC mismatch"),
            Self::BlobCrc => f.write_str("blob CRC mismatch"),
            Self::ArchHash => f.write_str("blob was exported for a different architecture"),
            Self::Arch => f.write_str("architecture description is malformed"),
            Self::Table => f.write_str("entry table does not match the architecture"),
            Self::Layout => f.write_str("entry outside the payload, overlapping or misaligned"),
            Self::EntryCrc => f.write_str("entry CRC mismatch"),
            Self::Parameter => f.write_str("parameter out of range"),
            Self::Misaligned => f.write_str("blob is not 4-byte aligned in memory"),
            Self::Arena => f.write_str("arena smaller than the plan needs"),
            Self::Input => f.write_str("input has the wrong length"),
            Self::Kernel(e) => write!(f, "kernel refused its parameters: {e}"),
        }
    }
}

impl core::error::Error for ModelError {}

impl From<crate::KernelError> for ModelError {
    fn from(e: crate::KernelError) -> Self {
        Self::Kernel(e)
    }
}

fn u16_at(b: &[u8], at: usize) -> Result<u16, ModelError> {
    let bytes: [u8; 2] = b.get(at..at + 2).and_then(|s| s.try_into().ok()).ok_or(ModelError::Length)?;
    Ok(u16::from_le_bytes(bytes))
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, ModelError> {
    let bytes: [u8; 4] = b.get(at..at + 4).and_then(|s| s.try_into().ok()).ok_or(ModelError::Length)?;
    Ok(u32::from_le_bytes(bytes))
}

fn u64_at(b: &[u8], at: usize) -> Result<u64, ModelError> {
    let bytes: [u8; 8] = b.get(at..at + 8).and_then(|s| s.try_into().ok()).ok_or(ModelError::Length)?;
    Ok(u64::from_le_bytes(bytes))
}

/// The parsed fixed header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Number of table entries.
    pub entry_count: usize,
    /// [`Arch::hash`] of the description the blob was exported for.
    pub arch_hash: u64,
    /// Payload offset.
    pub payload_offset: usize,
    /// Payload length.
    pub payload_len: usize,
    /// Total length including the trailing CRC.
    pub total_len: usize,
}

/// The [`Arch::hash`] a blob records, from its fixed header alone (length,
/// magic, version and header CRC checked; not the rest of the blob): which
/// description to validate it against, without paying for the whole-blob
/// CRC twice. [`parse_header`] checks everything.
pub fn arch_hash(blob: &[u8]) -> Result<u64, ModelError> {
    fixed_header(blob).map(|h| h.arch_hash)
}

/// The fixed header's fields, after its length, magic, version and CRC.
fn fixed_header(blob: &[u8]) -> Result<Header, ModelError> {
    if blob.len() < HEADER_LEN + 4 {
        return Err(ModelError::Length);
    }
    if blob.get(..8) != Some(&MAGIC[..]) {
        return Err(ModelError::Magic);
    }
    if u16_at(blob, 8)? != VERSION {
        return Err(ModelError::Version);
    }
    let header_crc = u32_at(blob, 44)?;
    if CRC32.checksum(blob.get(..44).ok_or(ModelError::Length)?) != header_crc {
        return Err(ModelError::HeaderCrc);
    }
    Ok(Header {
        entry_count: u32_at(blob, 12)? as usize,
        arch_hash: u64_at(blob, 16)?,
        payload_offset: u32_at(blob, 28)? as usize,
        payload_len: u32_at(blob, 32)? as usize,
        total_len: u32_at(blob, 36)? as usize,
    })
}

/// Checks everything that does not need the description: length, magic,
/// version, header CRC, whole-blob CRC, table and payload bounds.
pub fn parse_header(blob: &[u8]) -> Result<Header, ModelError> {
    let h = fixed_header(blob)?;
    if usize::from(u16_at(blob, 10)?) != HEADER_LEN
        || u32_at(blob, 24)? as usize != HEADER_LEN
        || u32_at(blob, 40)? != 0
    {
        return Err(ModelError::Layout);
    }
    if h.total_len != blob.len() {
        return Err(ModelError::Length);
    }
    let body = blob.get(..blob.len() - 4).ok_or(ModelError::Length)?;
    if CRC32.checksum(body) != u32_at(blob, blob.len() - 4)? {
        return Err(ModelError::BlobCrc);
    }
    let table_end = h.entry_count.checked_mul(ENTRY_LEN).and_then(|t| t.checked_add(HEADER_LEN));
    let payload_end = h.payload_offset.checked_add(h.payload_len);
    match (table_end, payload_end) {
        (Some(t), Some(p)) if t <= h.payload_offset && p == blob.len() - 4 && h.entry_count <= MAX_ENTRIES => Ok(h),
        _ => Err(ModelError::Layout),
    }
}

/// One table entry as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StoredEntry {
    /// What the entry says it is.
    pub spec: EntrySpec,
    /// Byte offset from the blob's start.
    pub offset: usize,
    /// CRC-32 of its bytes.
    pub crc: u32,
}

/// Entry `i` of the table (bounds already checked by [`parse_header`]).
pub fn stored_entry(blob: &[u8], i: usize) -> Result<StoredEntry, ModelError> {
    let at = HEADER_LEN + i * ENTRY_LEN;
    let role = Role::from_u8(*blob.get(at + 2).ok_or(ModelError::Length)?).ok_or(ModelError::Table)?;
    let dtype = match blob.get(at + 3) {
        Some(1) => DType::I8,
        Some(2) => DType::I32,
        Some(3) => DType::F32,
        _ => return Err(ModelError::Table),
    };
    Ok(StoredEntry {
        spec: EntrySpec { layer: u16_at(blob, at)?, role, dtype, count: u32_at(blob, at + 8)? },
        offset: u32_at(blob, at + 4)? as usize,
        crc: u32_at(blob, at + 12)?,
    })
}

/// The payload-relative layout a writer must produce for `specs`:
/// `(payload_offset, entry offsets, total length)`.
pub fn layout(specs: &[EntrySpec], offsets: &mut [usize]) -> (usize, usize) {
    let payload_offset = (HEADER_LEN + specs.len() * ENTRY_LEN).next_multiple_of(PAYLOAD_ALIGN);
    let mut at = payload_offset;
    for (spec, slot) in specs.iter().zip(offsets.iter_mut()) {
        *slot = at;
        at = (at + spec.count as usize * spec.dtype.size()).next_multiple_of(PAYLOAD_ALIGN);
    }
    (payload_offset, at + 4)
}

/// Bytes of a blob for `arch`.
#[must_use]
pub fn blob_len(arch: &Arch) -> usize {
    let mut specs = [EntrySpec { layer: 0, role: Role::Weights, dtype: DType::I8, count: 0 }; MAX_ENTRIES];
    let n = expected_entries(arch, &mut specs);
    let mut offsets = [0usize; MAX_ENTRIES];
    layout(specs.get(..n).unwrap_or(&[]), &mut offsets).1
}

/// Writes a blob for `arch` into `out` (exactly [`blob_len`] bytes). `fill`
/// is called once per entry of [`expected_entries`], in order, with the
/// entry's spec and its bytes to fill (little-endian elements).
pub fn write_blob(
    arch: &Arch,
    mut fill: impl FnMut(&EntrySpec, &mut [u8]) -> Result<(), ModelError>,
    out: &mut [u8],
) -> Result<(), ModelError> {
    arch.check().map_err(|_| ModelError::Arch)?;
    let mut specs = [EntrySpec { layer: 0, role: Role::Weights, dtype: DType::I8, count: 0 }; MAX_ENTRIES];
    let n = expected_entries(arch, &mut specs);
    let specs = specs.get(..n).ok_or(ModelError::Table)?;
    let mut offsets = [0usize; MAX_ENTRIES];
    let (payload_offset, total) = layout(specs, &mut offsets);
    if out.len() != total {
        return Err(ModelError::Length);
    }
    out.fill(0);
    let put = |out: &mut [u8], at: usize, bytes: &[u8]| -> Result<(), ModelError> {
        out.get_mut(at..at + bytes.len()).ok_or(ModelError::Length)?.copy_from_slice(bytes);
        Ok(())
    };
    let to_u32 = |v: usize| u32::try_from(v).map_err(|_| ModelError::Length);
    for (i, (spec, &offset)) in specs.iter().zip(offsets.iter()).enumerate() {
        let len = spec.count as usize * spec.dtype.size();
        let bytes = out.get_mut(offset..offset + len).ok_or(ModelError::Length)?;
        fill(spec, bytes)?;
        let crc = CRC32.checksum(bytes);
        let at = HEADER_LEN + i * ENTRY_LEN;
        put(out, at, &spec.layer.to_le_bytes())?;
        put(out, at + 2, &[spec.role as u8, spec.dtype as u8])?;
        put(out, at + 4, &to_u32(offset)?.to_le_bytes())?;
        put(out, at + 8, &spec.count.to_le_bytes())?;
        put(out, at + 12, &crc.to_le_bytes())?;
    }
    put(out, 0, &MAGIC)?;
    put(out, 8, &VERSION.to_le_bytes())?;
    put(out, 10, &(HEADER_LEN as u16).to_le_bytes())?;
    put(out, 12, &to_u32(n)?.to_le_bytes())?;
    put(out, 16, &arch.hash().to_le_bytes())?;
    put(out, 24, &(HEADER_LEN as u32).to_le_bytes())?;
    put(out, 28, &to_u32(payload_offset)?.to_le_bytes())?;
    put(out, 32, &to_u32(total - 4 - payload_offset)?.to_le_bytes())?;
    put(out, 36, &to_u32(total)?.to_le_bytes())?;
    let header_crc = CRC32.checksum(out.get(..44).ok_or(ModelError::Length)?);
    put(out, 44, &header_crc.to_le_bytes())?;
    let body_crc = CRC32.checksum(out.get(..total - 4).ok_or(ModelError::Length)?);
    put(out, total - 4, &body_crc.to_le_bytes())
}
