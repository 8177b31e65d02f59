//! The byte layout shared by every index file (see `index-format.md` §2).
//!
//! ```text
//! offset 0     +--------------------------------------+
//!              | FileHeader (128 B, little-endian)    |  magic, version, lengths,
//!              |                                      |  64 B kind-specific meta,
//!              |                                      |  table_crc, header_crc
//! 128          +--------------------------------------+
//!              | data region (sections, each 64-B     |  covered by the block
//!              |  aligned; zero padding to 64 B)      |  checksum table
//! table_offset +--------------------------------------+
//!              | block table: n_blocks × u32 crc32    |  crc32 of each block_size
//!              |                                      |  slice of the data region
//! file_len     +--------------------------------------+
//! ```
//!
//! Headers are `#[repr(C)]` with explicit padding and are copied out of the
//! mapped bytes with `bytemuck::pod_read_unaligned` after the length check;
//! slices of the data region are cast with `bytemuck::try_cast_slice`, which
//! validates size and alignment. The crate refuses to build on big-endian
//! targets, so native order is little-endian.

use super::error::{IndexError, Result};
use bytemuck::{Pod, Zeroable};
use memmap2::Mmap;
use rayon::prelude::*;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU8, Ordering};

/// Defined with the search algorithms; its on-disk codes are below.
pub use crate::search::Metric;

const _: () = assert!(
    cfg!(target_endian = "little"),
    "the viewdex index format is little-endian and read by casting"
);

/// Format version written by this build.
pub const FORMAT_VERSION: u32 = 1;
/// Oldest format version this reader accepts.
pub const MIN_READ_VERSION: u32 = 1;
/// Size of every file header.
pub const HEADER_LEN: usize = 128;
/// Bytes of data per checksum block.
pub const BLOCK_SIZE: u32 = 1 << 20;
/// Smallest and largest `block_size` a reader accepts. The writer uses
/// [`BLOCK_SIZE`]; the floor bounds the per-block state a reader keeps
/// (one byte per block) to 1/4096 of the file, whatever a header says.
pub const MIN_BLOCK_SIZE: u32 = 4096;
pub const MAX_BLOCK_SIZE: u32 = 1 << 30;
/// Alignment of every section.
pub const ALIGN: u64 = 64;

pub const MAGIC_MANIFEST: [u8; 8] = *b"VDXMANIF";
pub const MAGIC_MODELS: [u8; 8] = *b"VDXMODEL";
pub const MAGIC_SHARD: [u8; 8] = *b"VDXSHARD";

/// Common header of every index file (128 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct FileHeader {
    pub magic: [u8; 8],
    pub version: u32,
    pub header_len: u32,
    pub file_len: u64,
    pub data_offset: u64,
    pub data_len: u64,
    pub table_offset: u64,
    pub block_size: u32,
    pub n_blocks: u32,
    /// Kind-specific fields (e.g. [`ShardMeta`]).
    pub meta: [u8; 64],
    pub table_crc: u32,
    /// crc32 of bytes 0..124 of the header.
    pub header_crc: u32,
}
const _: () = assert!(std::mem::size_of::<FileHeader>() == HEADER_LEN);

impl FileHeader {
    pub fn compute_crc(&self) -> u32 {
        crc32fast::hash(&bytemuck::bytes_of(self)[..HEADER_LEN - 4])
    }
}

/// Element type of a shard matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dtype {
    F32,
    F16,
    /// i8 with one f32 scale per row (value = q · scale[row]).
    I8Row,
    /// i8 with one f32 scale for the whole shard.
    I8Shard,
}

impl Dtype {
    pub fn code(self) -> u32 {
        match self {
            Dtype::F32 => 1,
            Dtype::F16 => 2,
            Dtype::I8Row => 3,
            Dtype::I8Shard => 4,
        }
    }
    pub fn from_code(c: u32) -> Option<Self> {
        Some(match c {
            1 => Dtype::F32,
            2 => Dtype::F16,
            3 => Dtype::I8Row,
            4 => Dtype::I8Shard,
            _ => return None,
        })
    }
    pub fn elem_size(self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::F16 => 2,
            Dtype::I8Row | Dtype::I8Shard => 1,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "f32",
            Dtype::F16 => "f16",
            Dtype::I8Row => "i8-row",
            Dtype::I8Shard => "i8-shard",
        }
    }
    /// Parses `f32`, `f16`, `i8` (= per-row scale), `i8-row`, `i8-shard`.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "f32" => Dtype::F32,
            "f16" => Dtype::F16,
            "i8" | "i8-row" => Dtype::I8Row,
            "i8-shard" => Dtype::I8Shard,
            _ => return None,
        })
    }
}

/// The on-disk codes of [`Metric`] (shard meta).
impl Metric {
    pub fn code(self) -> u32 {
        match self {
            Metric::L2 => 1,
            Metric::Cosine => 2,
        }
    }
    pub fn from_code(c: u32) -> Option<Self> {
        match c {
            1 => Some(Metric::L2),
            2 => Some(Metric::Cosine),
            _ => None,
        }
    }
}

pub fn align_up(x: u64, a: u64) -> u64 {
    x.div_ceil(a) * a
}

/// Writes one index file sequentially into `<final>.tmp`, checksumming the
/// data region block by block as it goes; `finish` writes table and header,
/// fsyncs and renames onto the final name.
pub struct FileWriter {
    tmp: PathBuf,
    path: PathBuf,
    out: BufWriter<File>,
    pos: u64,
    block: crc32fast::Hasher,
    in_block: u32,
    table: Vec<u32>,
}

impl FileWriter {
    pub fn create(path: &Path) -> Result<Self> {
        let tmp = path.with_extension("vdx.tmp");
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| IndexError::io(&tmp, e))?;
        let mut out = BufWriter::with_capacity(1 << 20, f);
        out.write_all(&[0u8; HEADER_LEN])
            .map_err(|e| IndexError::io(&tmp, e))?;
        Ok(FileWriter {
            tmp,
            path: path.to_path_buf(),
            out,
            pos: HEADER_LEN as u64,
            block: crc32fast::Hasher::new(),
            in_block: 0,
            table: Vec::new(),
        })
    }

    /// Current file offset.
    pub fn pos(&self) -> u64 {
        self.pos
    }

    pub fn write(&mut self, mut bytes: &[u8]) -> Result<()> {
        self.out
            .write_all(bytes)
            .map_err(|e| IndexError::io(&self.tmp, e))?;
        self.pos += bytes.len() as u64;
        while !bytes.is_empty() {
            let room = (BLOCK_SIZE - self.in_block) as usize;
            let n = room.min(bytes.len());
            self.block.update(&bytes[..n]);
            self.in_block += n as u32;
            bytes = &bytes[n..];
            if self.in_block == BLOCK_SIZE {
                let h = std::mem::replace(&mut self.block, crc32fast::Hasher::new());
                self.table.push(h.finalize());
                self.in_block = 0;
            }
        }
        Ok(())
    }

    /// Zero-pads to the next multiple of [`ALIGN`]; returns the new offset.
    pub fn align(&mut self) -> Result<u64> {
        let pad = (align_up(self.pos, ALIGN) - self.pos) as usize;
        self.write(&[0u8; ALIGN as usize][..pad])?;
        Ok(self.pos)
    }

    /// Maps what was written so far (read-only), e.g. to build a graph over
    /// the matrix just written.
    pub fn map_written(&mut self) -> Result<Mmap> {
        self.out.flush().map_err(|e| IndexError::io(&self.tmp, e))?;
        // SAFETY: the temp file is private to this writer until renamed;
        // nothing truncates it while the map lives.
        unsafe { Mmap::map(self.out.get_ref()) }.map_err(|e| IndexError::io(&self.tmp, e))
    }

    /// Writes table and header, fsyncs, renames; returns the header.
    pub fn finish(mut self, magic: [u8; 8], meta: [u8; 64]) -> Result<FileHeader> {
        self.align()?;
        if self.in_block > 0 {
            let h = std::mem::replace(&mut self.block, crc32fast::Hasher::new());
            self.table.push(h.finalize());
        }
        let data_len = self.pos - HEADER_LEN as u64;
        let table_offset = self.pos;
        let table_bytes: &[u8] = bytemuck::cast_slice(&self.table);
        let table_crc = crc32fast::hash(table_bytes);
        let n_blocks = self.table.len() as u32;
        let table = std::mem::take(&mut self.table);
        self.out
            .write_all(bytemuck::cast_slice(&table))
            .map_err(|e| IndexError::io(&self.tmp, e))?;
        let file_len = table_offset + table.len() as u64 * 4;
        let mut h = FileHeader {
            magic,
            version: FORMAT_VERSION,
            header_len: HEADER_LEN as u32,
            file_len,
            data_offset: HEADER_LEN as u64,
            data_len,
            table_offset,
            block_size: BLOCK_SIZE,
            n_blocks,
            meta,
            table_crc,
            header_crc: 0,
        };
        h.header_crc = h.compute_crc();
        let io = |e| IndexError::io(&self.tmp, e);
        self.out.seek(SeekFrom::Start(0)).map_err(io)?;
        self.out.write_all(bytemuck::bytes_of(&h)).map_err(io)?;
        self.out.flush().map_err(io)?;
        self.out.get_ref().sync_all().map_err(io)?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| IndexError::io(&self.path, e))?;
        Ok(h)
    }
}

/// A mapped, header-validated index file.
///
/// Opening checks the header and the block table only. The data blocks are
/// checked on first use ([`MappedFile::check_blocks`]): each block once per
/// mapping, its verdict kept in `block_state`, so a flipped bit is an error
/// the first time anything reads it instead of a silently wrong answer.
pub struct MappedFile {
    pub path: PathBuf,
    pub header: FileHeader,
    map: Option<Mmap>,
    /// Per data block: [`UNCHECKED`], [`GOOD`] or [`BAD`].
    block_state: Box<[AtomicU8]>,
}

const UNCHECKED: u8 = 0;
const GOOD: u8 = 1;
const BAD: u8 = 2;

/// A block whose checksum does not match.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BadBlock {
    pub block: u32,
    /// File offsets `[start, end)` of the block.
    pub start: u64,
    pub end: u64,
}

impl MappedFile {
    /// Maps `path` and validates magic, version, header checksum, length and
    /// the block table's checksum. Reads only the header and the table.
    ///
    /// Only regular files are opened: the kind is checked before the open
    /// (so a FIFO never blocks it and a device is never opened), and again
    /// on the open descriptor, which is opened non-blocking in case the
    /// entry was swapped in between.
    pub fn open(path: &Path, magic: [u8; 8], kind: &'static str) -> Result<Self> {
        check_regular(path)?;
        let f = open_nonblocking(path)?;
        let md = f.metadata().map_err(|e| IndexError::io(path, e))?;
        if !md.is_file() {
            return Err(not_regular(path, &md.file_type()));
        }
        let actual = md.len();
        if actual < HEADER_LEN as u64 {
            if actual >= 8 {
                let found = read_prefix(&f, path)?;
                if found != magic {
                    return Err(IndexError::WrongMagic {
                        path: path.into(),
                        expected: kind,
                        found: kind_of_magic(&found),
                    });
                }
            }
            return Err(IndexError::Truncated {
                path: path.into(),
                expected: HEADER_LEN as u64,
                actual,
            });
        }
        // SAFETY: index files are immutable once renamed into place; the
        // writer never modifies a published file (it writes a new one and
        // renames), so the mapping does not change under us.
        let map = unsafe { Mmap::map(&f) }.map_err(|e| IndexError::io(path, e))?;
        let header: FileHeader = bytemuck::pod_read_unaligned(&map[..HEADER_LEN]);
        if header.magic != magic {
            return Err(IndexError::WrongMagic {
                path: path.into(),
                expected: kind,
                found: kind_of_magic(&header.magic),
            });
        }
        if !(MIN_READ_VERSION..=FORMAT_VERSION).contains(&header.version) {
            return Err(IndexError::UnsupportedVersion {
                path: path.into(),
                found: header.version,
                accepted: format!("{MIN_READ_VERSION}..={FORMAT_VERSION}"),
            });
        }
        if header.header_crc != header.compute_crc() {
            return Err(IndexError::Checksum {
                path: path.into(),
                region: "header".into(),
            });
        }
        if actual != header.file_len {
            if actual < header.file_len {
                return Err(IndexError::Truncated {
                    path: path.into(),
                    expected: header.file_len,
                    actual,
                });
            }
            return Err(IndexError::inconsistent(
                path,
                format!("{actual} bytes, header says {}", header.file_len),
            ));
        }
        let bs = header.block_size as u64;
        let ok = header.header_len as usize == HEADER_LEN
            && header.data_offset == HEADER_LEN as u64
            && (MIN_BLOCK_SIZE..=MAX_BLOCK_SIZE).contains(&header.block_size)
            && header.data_offset.checked_add(header.data_len) == Some(header.table_offset)
            && header.data_len.div_ceil(bs) == header.n_blocks as u64
            && header.table_offset.checked_add(header.n_blocks as u64 * 4) == Some(header.file_len);
        if !ok {
            return Err(IndexError::inconsistent(
                path,
                "header lengths do not add up",
            ));
        }
        let t = header.table_offset as usize;
        let table = &map[t..t + header.n_blocks as usize * 4];
        if crc32fast::hash(table) != header.table_crc {
            return Err(IndexError::Checksum {
                path: path.into(),
                region: "block table".into(),
            });
        }
        let block_state = (0..header.n_blocks)
            .map(|_| AtomicU8::new(UNCHECKED))
            .collect();
        Ok(MappedFile {
            path: path.into(),
            header,
            map: Some(map),
            block_state,
        })
    }

    pub fn bytes(&self) -> &[u8] {
        self.map.as_deref().unwrap_or(&[])
    }

    /// The bytes `[offset, offset+len)`, which must lie in the data region.
    pub fn slice(&self, offset: u64, len: u64, what: &str) -> Result<&[u8]> {
        let h = &self.header;
        let end = offset.checked_add(len);
        match end {
            Some(end) if offset >= h.data_offset && end <= h.table_offset => {
                Ok(&self.bytes()[offset as usize..end as usize])
            }
            _ => Err(IndexError::inconsistent(
                &self.path,
                format!("{what} [{offset}, +{len}) lies outside the data region"),
            )),
        }
    }

    /// File offsets `[start, end)` of data block `i`.
    fn block_bounds(&self, i: usize) -> (u64, u64) {
        let h = &self.header;
        let start = h.data_offset + i as u64 * h.block_size as u64;
        (start, (start + h.block_size as u64).min(h.table_offset))
    }

    /// Recomputes block `i`'s checksum and records the verdict.
    fn check_block(&self, i: usize) -> bool {
        let (start, end) = self.block_bounds(i);
        let t = self.header.table_offset as usize + 4 * i;
        let b = self.bytes();
        let want = u32::from_le_bytes(b[t..t + 4].try_into().unwrap());
        let ok = crc32fast::hash(&b[start as usize..end as usize]) == want;
        self.block_state[i].store(if ok { GOOD } else { BAD }, Ordering::Release);
        ok
    }

    fn bad_block(&self, i: usize) -> BadBlock {
        let (start, end) = self.block_bounds(i);
        BadBlock {
            block: i as u32,
            start,
            end,
        }
    }

    /// Checks every data block overlapping file bytes `[start, end)` that
    /// was not checked before (in parallel when there are several), and
    /// returns the first bad one. A block is checksummed once per mapping:
    /// later calls cost one atomic load per block. Two threads may race to
    /// check the same block; both reach the same verdict.
    pub fn check_blocks(&self, start: u64, end: u64) -> std::result::Result<(), BadBlock> {
        let h = &self.header;
        let s = start.max(h.data_offset);
        let e = end.min(h.table_offset);
        if e <= s || h.n_blocks == 0 {
            return Ok(());
        }
        let bs = h.block_size as u64;
        let first = ((s - h.data_offset) / bs) as usize;
        let last = ((e - 1 - h.data_offset) / bs) as usize;
        let state = |i: usize| self.block_state[i].load(Ordering::Acquire);
        if (first..=last).all(|i| state(i) == GOOD) {
            return Ok(());
        }
        if last > first {
            (first..=last).into_par_iter().for_each(|i| {
                if state(i) == UNCHECKED {
                    self.check_block(i);
                }
            });
        } else if state(first) == UNCHECKED {
            self.check_block(first);
        }
        match (first..=last).find(|&i| state(i) == BAD) {
            Some(i) => Err(self.bad_block(i)),
            None => Ok(()),
        }
    }

    /// Checks every block (in parallel); returns the bad ones in block
    /// order (empty = clean).
    pub fn verify_blocks(&self) -> Vec<BadBlock> {
        (0..self.header.n_blocks as usize)
            .into_par_iter()
            .filter(|&i| !self.check_block(i))
            .map(|i| self.bad_block(i))
            .collect()
    }
}

/// What kind of file system entry `t` is, in words.
fn kind_name(t: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_symlink() {
        "a symlink"
    } else {
        "not a regular file"
    }
}

fn not_regular(path: &Path, t: &std::fs::FileType) -> IndexError {
    IndexError::NotRegularFile {
        path: path.into(),
        what: kind_name(t).into(),
    }
}

/// Fails unless `path` is (or is a symlink to) a regular file; only stats,
/// never opens, so a FIFO or a device cannot block or be disturbed.
pub fn check_regular(path: &Path) -> Result<()> {
    let md = std::fs::metadata(path).map_err(|e| IndexError::io(path, e))?;
    if md.is_file() {
        Ok(())
    } else {
        Err(not_regular(path, &md.file_type()))
    }
}

/// Opens read-only with `O_NONBLOCK`: should a FIFO replace the file after
/// [`check_regular`], the open returns at once (and the descriptor's type is
/// checked) instead of waiting for a writer. No effect on regular files.
fn open_nonblocking(path: &Path) -> Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| IndexError::io(path, e))
}

/// Why `name` (from a manifest) is not a plain file name, if it is not.
pub fn file_name_problem(name: &str) -> Option<&'static str> {
    Some(if name.is_empty() {
        "it is empty"
    } else if name.contains('\0') {
        "it contains a NUL byte"
    } else if name.starts_with('/') {
        "it is an absolute path"
    } else if name.contains('/') || name.contains('\\') {
        "it contains a path separator"
    } else if name == "." || name == ".." {
        "it names a folder (`.` or `..`)"
    } else if name.len() > 255 {
        "it is longer than 255 bytes"
    } else {
        return None;
    })
}

/// The path of index file `name` in folder `dir`, as listed by the manifest
/// at `manifest`. A manifest comes from whoever made the index, so a name
/// must be a plain file name (no separator, not `.`/`..`, no NUL); the
/// entry must exist, and a symlink must point at a file in the same folder.
/// The kind of the entry (regular file) is checked by [`MappedFile::open`].
pub fn index_file(dir: &Path, name: &str, manifest: &Path) -> Result<PathBuf> {
    if let Some(why) = file_name_problem(name) {
        let mut shown: String = name.chars().take(80).collect();
        if shown.len() < name.len() {
            shown.push('…');
        }
        return Err(IndexError::BadFileName {
            manifest: manifest.into(),
            name: format!("{shown:?}"),
            why,
        });
    }
    let p = dir.join(name);
    let md = std::fs::symlink_metadata(&p).map_err(|e| IndexError::io(&p, e))?;
    if md.file_type().is_symlink() {
        let target = std::fs::canonicalize(&p).map_err(|e| IndexError::io(&p, e))?;
        let home = std::fs::canonicalize(dir).map_err(|e| IndexError::io(dir, e))?;
        if target.parent() != Some(home.as_path()) {
            return Err(IndexError::NotRegularFile {
                path: p,
                what: "a symlink that leads out of the index folder".into(),
            });
        }
    }
    Ok(p)
}

fn read_prefix(f: &File, path: &Path) -> Result<[u8; 8]> {
    use std::io::Read;
    let mut b = [0u8; 8];
    let mut r = f;
    r.read_exact(&mut b).map_err(|e| IndexError::io(path, e))?;
    Ok(b)
}

/// The kind of index file a magic belongs to, if any (for error messages,
/// which describe a foreign magic instead of quoting its bytes).
fn kind_of_magic(m: &[u8; 8]) -> Option<&'static str> {
    Some(match m {
        m if *m == MAGIC_MANIFEST => "manifest",
        m if *m == MAGIC_MODELS => "model table",
        m if *m == MAGIC_SHARD => "shard",
        m if *m == MAGIC_SILHOUETTES => "silhouette table",
        m if *m == super::sources::MAGIC_SOURCES => "source table",
        b"VDXBUILD" => "build spec",
        _ => return None,
    })
}

/// Kind-specific header fields of a shard file (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct ShardMeta {
    pub viewpoint: u32,
    pub dim: u32,
    pub dtype: u32,
    pub metric: u32,
    pub n_rows: u64,
    pub matrix_offset: u64,
    /// 0 unless dtype is i8-row: n_rows × f32.
    pub scales_offset: u64,
    /// The scale of an i8-shard matrix (else 0).
    pub shard_scale: f32,
    pub _pad0: u32,
    /// 0 when the shard has no graph.
    pub graph_offset: u64,
    pub graph_len: u64,
}
const _: () = assert!(std::mem::size_of::<ShardMeta>() == 64);

/// Kind-specific header fields of the model table (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct ModelsMeta {
    pub n_rows: u64,
    pub records_offset: u64,
    pub strings_offset: u64,
    pub strings_len: u64,
    pub n_categories: u32,
    pub _pad0: u32,
    pub _reserved: [u64; 3],
}
const _: () = assert!(std::mem::size_of::<ModelsMeta>() == 64);

/// Kind-specific header fields of the manifest (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct ManifestMeta {
    pub json_offset: u64,
    pub json_len: u64,
    pub _reserved: [u64; 6],
}
const _: () = assert!(std::mem::size_of::<ManifestMeta>() == 64);

/// Turns a meta struct into the header's 64 meta bytes.
pub fn meta_bytes<T: Pod>(m: &T) -> [u8; 64] {
    let mut out = [0u8; 64];
    out.copy_from_slice(bytemuck::bytes_of(m));
    out
}

/// Reads a meta struct back out of a header.
pub fn read_meta<T: Pod>(h: &FileHeader) -> T {
    bytemuck::pod_read_unaligned(&h.meta)
}

pub const MAGIC_SILHOUETTES: [u8; 8] = *b"VDXSILHO";

/// Kind-specific header fields of the silhouette table (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct SilhouettesMeta {
    pub n_rows: u64,
    pub n_viewpoints: u32,
    /// Side of each silhouette in pixels (32).
    pub side: u32,
    /// Bytes per silhouette (side² / 8).
    pub bytes_per_view: u32,
    /// 1 = framed to the tight square box of the set pixels.
    pub framing: u32,
    pub data_offset: u64,
    pub _reserved: [u64; 4],
}
const _: () = assert!(std::mem::size_of::<SilhouettesMeta>() == 64);
