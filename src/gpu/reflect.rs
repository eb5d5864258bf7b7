//! Reads what pipeline creation needs straight from the SPIR-V words: buffer
//! bindings (storage buffers and arrays of uniform blocks), the push-constant
//! block's members and the declared specialization-constant ids.
//!
//! Written here rather than taken from the spirv-reflect crate: its 0.2.3
//! release cannot parse SPIR-V 1.4+ interfaces, aborts under Rust's debug UB
//! checks, and rejects current glslang's optimised modules ("Invalid ID
//! Reference"). The subset a compute kernel needs is small.
use std::collections::HashMap;

const MAGIC: u32 = 0x0723_0203;
mod op {
    pub const NAME: u32 = 5;
    pub const MEMBER_NAME: u32 = 6;
    pub const TYPE_BOOL: u32 = 20;
    pub const TYPE_INT: u32 = 21;
    pub const TYPE_FLOAT: u32 = 22;
    pub const TYPE_VECTOR: u32 = 23;
    pub const TYPE_MATRIX: u32 = 24;
    pub const TYPE_ARRAY: u32 = 28;
    pub const TYPE_RUNTIME_ARRAY: u32 = 29;
    pub const TYPE_STRUCT: u32 = 30;
    pub const TYPE_POINTER: u32 = 32;
    pub const CONSTANT: u32 = 43;
    pub const VARIABLE: u32 = 59;
    pub const DECORATE: u32 = 71;
    pub const MEMBER_DECORATE: u32 = 72;
}
mod decoration {
    pub const SPEC_ID: u32 = 1;
    pub const BLOCK: u32 = 2;
    pub const BUFFER_BLOCK: u32 = 3;
    pub const ARRAY_STRIDE: u32 = 6;
    pub const NON_WRITABLE: u32 = 24;
    pub const NON_READABLE: u32 = 25;
    pub const BINDING: u32 = 33;
    pub const DESCRIPTOR_SET: u32 = 34;
    pub const OFFSET: u32 = 35;
}
mod storage {
    pub const UNIFORM: u32 = 2;
    pub const PUSH_CONSTANT: u32 = 9;
    pub const STORAGE_BUFFER: u32 = 12;
}

#[derive(Clone, Debug, PartialEq)]
pub struct BufferBinding {
    pub set: u32,
    pub binding: u32,
    /// The GLSL block name, e.g. "Keys".
    pub block: String,
    pub kind: BindingKind,
    pub access: Access,
}

/// What a kernel may do to a buffer: GLSL `readonly` / `writeonly`
/// (SPIR-V NonWritable / NonReadable on the variable or on every member of
/// its block); uniform blocks are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    Write,
    ReadWrite,
}

impl Access {
    pub fn reads(self) -> bool {
        self != Self::Write
    }

    pub fn writes(self) -> bool {
        self != Self::Read
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    Storage,
    /// `count` uniform blocks of `block_bytes` each (an array, or one block).
    Uniform {
        count: u32,
        block_bytes: u32,
    },
}

/// Layout facts of one compute kernel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Reflected {
    pub buffers: Vec<BufferBinding>,
    pub push_size: u32,
    /// Push-constant members as (name, offset, size).
    pub push_fields: Vec<(String, u32, u32)>,
    pub spec_ids: Vec<u32>,
}

#[derive(Clone, Debug)]
enum Type {
    Scalar(u32),
    Vector(u32, u32),
    Matrix(u32, u32),
    Array(u32, u32),
    RuntimeArray,
    Struct(Vec<u32>),
    Pointer(u32),
}

fn string_at(words: &[u32]) -> String {
    let bytes: Vec<u8> = words
        .iter()
        .flat_map(|w| w.to_le_bytes())
        .take_while(|&b| b != 0)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// A binding's access from whether the variable, or every member of its
/// block, `has` the NonWritable / NonReadable decorations.
fn access_of(kind: BindingKind, block: &str, has: impl Fn(u32) -> bool) -> Result<Access, String> {
    if matches!(kind, BindingKind::Uniform { .. }) {
        return Ok(Access::Read);
    }
    match (has(decoration::NON_WRITABLE), has(decoration::NON_READABLE)) {
        (true, false) => Ok(Access::Read),
        (false, true) => Ok(Access::Write),
        (true, true) => Err(format!(
            "storage block {block} is both readonly and writeonly"
        )),
        (false, false) => Ok(Access::ReadWrite),
    }
}

/// The byte size of type `id` (runtime arrays count 0).
fn type_size(
    id: u32,
    types: &HashMap<u32, Type>,
    constants: &HashMap<u32, u32>,
    decorations: &HashMap<(u32, u32), u32>,
    offsets: &HashMap<(u32, u32), u32>,
) -> Result<u32, String> {
    let recurse = |t| type_size(t, types, constants, decorations, offsets);
    match types
        .get(&id)
        .ok_or_else(|| format!("unknown type id {id}"))?
    {
        Type::Scalar(bytes) => Ok(*bytes),
        Type::Vector(c, n) | Type::Matrix(c, n) => Ok(recurse(*c)? * n),
        Type::Array(elem, len) => {
            let len = constants.get(len).ok_or("array length is not a constant")?;
            let stride = match decorations.get(&(id, decoration::ARRAY_STRIDE)) {
                Some(s) => *s,
                None => recurse(*elem)?,
            };
            Ok(stride * len)
        }
        Type::RuntimeArray => Ok(0),
        Type::Struct(members) => {
            let mut end = 0;
            for (i, m) in members.iter().enumerate() {
                let offset = offsets.get(&(id, i as u32)).copied().unwrap_or(0);
                end = end.max(offset + recurse(*m)?);
            }
            Ok(end)
        }
        Type::Pointer(_) => Ok(8),
    }
}

/// The instructions of a module that reflection reads, by id.
#[derive(Default)]
struct Module {
    names: HashMap<u32, String>,
    member_names: HashMap<(u32, u32), String>,
    decorations: HashMap<(u32, u32), u32>,
    member_offsets: HashMap<(u32, u32), u32>,
    /// (struct, decoration) -> the members that carry it.
    member_flags: HashMap<(u32, u32), Vec<u32>>,
    types: HashMap<u32, Type>,
    constants: HashMap<u32, u32>,
    /// (pointer type, id, storage class)
    variables: Vec<(u32, u32, u32)>,
}

impl Module {
    fn parse(words: &[u32]) -> Result<Self, String> {
        if words.len() < 5 || words[0] != MAGIC {
            return Err("not a SPIR-V module (bad magic number)".into());
        }
        let mut m = Self::default();
        let mut at = 5;
        while at < words.len() {
            let count = (words[at] >> 16) as usize;
            let opcode = words[at] & 0xffff;
            if count == 0 || at + count > words.len() {
                return Err(format!("truncated instruction at word {at}"));
            }
            m.read(opcode, &words[at + 1..at + count]);
            at += count;
        }
        Ok(m)
    }

    /// One instruction's operands `w`.
    fn read(&mut self, opcode: u32, w: &[u32]) {
        let types = &mut self.types;
        match opcode {
            op::NAME if !w.is_empty() => {
                self.names.insert(w[0], string_at(&w[1..]));
            }
            op::MEMBER_NAME if w.len() >= 2 => {
                self.member_names.insert((w[0], w[1]), string_at(&w[2..]));
            }
            op::DECORATE if w.len() >= 2 => {
                self.decorations
                    .insert((w[0], w[1]), w.get(2).copied().unwrap_or(0));
            }
            op::MEMBER_DECORATE if w.len() >= 4 && w[2] == decoration::OFFSET => {
                self.member_offsets.insert((w[0], w[1]), w[3]);
            }
            op::MEMBER_DECORATE if w.len() >= 3 => {
                self.member_flags
                    .entry((w[0], w[2]))
                    .or_default()
                    .push(w[1]);
            }
            op::TYPE_BOOL if !w.is_empty() => {
                types.insert(w[0], Type::Scalar(4));
            }
            op::TYPE_INT | op::TYPE_FLOAT if w.len() >= 2 => {
                types.insert(w[0], Type::Scalar(w[1] / 8));
            }
            op::TYPE_VECTOR if w.len() >= 3 => {
                types.insert(w[0], Type::Vector(w[1], w[2]));
            }
            op::TYPE_MATRIX if w.len() >= 3 => {
                types.insert(w[0], Type::Matrix(w[1], w[2]));
            }
            op::TYPE_ARRAY if w.len() >= 3 => {
                types.insert(w[0], Type::Array(w[1], w[2]));
            }
            op::TYPE_RUNTIME_ARRAY if !w.is_empty() => {
                types.insert(w[0], Type::RuntimeArray);
            }
            op::TYPE_STRUCT if !w.is_empty() => {
                types.insert(w[0], Type::Struct(w[1..].to_vec()));
            }
            op::TYPE_POINTER if w.len() >= 3 => {
                types.insert(w[0], Type::Pointer(w[2]));
            }
            op::CONSTANT if w.len() >= 3 => {
                self.constants.insert(w[1], w[2]);
            }
            op::VARIABLE if w.len() >= 3 => self.variables.push((w[0], w[1], w[2])),
            _ => {}
        }
    }

    fn size_of(&self, id: u32) -> Result<u32, String> {
        type_size(
            id,
            &self.types,
            &self.constants,
            &self.decorations,
            &self.member_offsets,
        )
    }

    /// Variable `id` (of type `pointee`, storage class `class`) as a buffer
    /// binding, or None when it is not a buffer.
    fn buffer_binding(
        &self,
        id: u32,
        pointee: u32,
        class: u32,
    ) -> Result<Option<BufferBinding>, String> {
        let (types, decorations) = (&self.types, &self.decorations);
        // An array of blocks decorates its element type.
        let (block, count) = match types.get(&pointee) {
            Some(Type::Array(elem, len)) => (
                *elem,
                *self
                    .constants
                    .get(len)
                    .ok_or("block array length is not a constant")?,
            ),
            _ => (pointee, 1),
        };
        let block_name = self.names.get(&block).cloned().unwrap_or_default();
        let kind = if class == storage::STORAGE_BUFFER
            || (class == storage::UNIFORM
                && decorations.contains_key(&(block, decoration::BUFFER_BLOCK)))
        {
            BindingKind::Storage
        } else if class == storage::UNIFORM && decorations.contains_key(&(block, decoration::BLOCK))
        {
            BindingKind::Uniform {
                count,
                block_bytes: self.size_of(block)?,
            }
        } else {
            return Ok(None);
        };
        let access = access_of(kind, &block_name, |d| {
            decorations.contains_key(&(id, d))
                || matches!(types.get(&block), Some(Type::Struct(members))
                if !members.is_empty() && (0..members.len() as u32).all(|m| {
                    self.member_flags.get(&(block, d)).is_some_and(|f| f.contains(&m))
                }))
        })?;
        if kind == BindingKind::Storage && count != 1 {
            return Err(format!(
                "storage block {block_name}: arrays of storage blocks are not used"
            ));
        }
        let decoration = |d| decorations.get(&(id, d)).copied().unwrap_or(0);
        Ok(Some(BufferBinding {
            set: decoration(decoration::DESCRIPTOR_SET),
            binding: decoration(decoration::BINDING),
            block: block_name,
            kind,
            access,
        }))
    }

    /// The push-constant block `pointee`: its size and members.
    fn push_constants(&self, pointee: u32, out: &mut Reflected) -> Result<(), String> {
        let Some(Type::Struct(members)) = self.types.get(&pointee) else {
            return Err("push constant variable is not a struct".into());
        };
        out.push_size = self.size_of(pointee)?;
        for (i, m) in members.iter().enumerate() {
            let key = (pointee, i as u32);
            out.push_fields.push((
                self.member_names.get(&key).cloned().unwrap_or_default(),
                self.member_offsets.get(&key).copied().unwrap_or(0),
                self.size_of(*m)?,
            ));
        }
        Ok(())
    }
}

pub fn reflect_spirv(words: &[u32]) -> Result<Reflected, String> {
    let module = Module::parse(words)?;
    let mut out = Reflected::default();
    for &(pointer, id, class) in &module.variables {
        // Only buffers and push constants are interface; shared and private
        // arrays may be sized by specialization constants.
        if ![
            storage::UNIFORM,
            storage::PUSH_CONSTANT,
            storage::STORAGE_BUFFER,
        ]
        .contains(&class)
        {
            continue;
        }
        let Some(&Type::Pointer(pointee)) = module.types.get(&pointer) else {
            continue;
        };
        if let Some(binding) = module.buffer_binding(id, pointee, class)? {
            out.buffers.push(binding);
        } else if class == storage::PUSH_CONSTANT {
            module.push_constants(pointee, &mut out)?;
        }
    }
    out.buffers.sort_by_key(|b| (b.set, b.binding));
    out.spec_ids = module
        .decorations
        .iter()
        .filter(|((_, d), _)| *d == decoration::SPEC_ID)
        .map(|(_, v)| *v)
        .collect();
    out.spec_ids.sort_unstable();
    out.spec_ids.dedup();
    Ok(out)
}
