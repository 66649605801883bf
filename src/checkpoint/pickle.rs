//! A pickle reader that records what a pickle would build as an inert object
//! graph. It never imports, looks up or calls anything: GLOBAL only yields a
//! name and REDUCE only records "callable(args)".
//!
//! Objects live in one arena and refer to each other by index, so shared and
//! cyclic references cost nothing, and dropping a deeply nested graph needs
//! no recursion.

use std::collections::HashMap;

/// The opcodes read here (pickletools' names).
mod op {
    pub const PROTO: u8 = 0x80;
    pub const FRAME: u8 = 0x95;
    pub const STOP: u8 = b'.';
    pub const MARK: u8 = b'(';
    pub const POP: u8 = b'0';
    pub const POP_MARK: u8 = b'1';
    pub const DUP: u8 = b'2';
    pub const NONE: u8 = b'N';
    pub const NEWTRUE: u8 = 0x88;
    pub const NEWFALSE: u8 = 0x89;
    pub const BININT: u8 = b'J';
    pub const BININT1: u8 = b'K';
    pub const BININT2: u8 = b'M';
    pub const LONG1: u8 = 0x8a;
    pub const LONG4: u8 = 0x8b;
    pub const BINFLOAT: u8 = b'G';
    pub const SHORT_BINUNICODE: u8 = 0x8c;
    pub const BINUNICODE: u8 = b'X';
    pub const BINUNICODE8: u8 = 0x8d;
    pub const BINSTRING: u8 = b'T';
    pub const SHORT_BINSTRING: u8 = b'U';
    pub const SHORT_BINBYTES: u8 = b'C';
    pub const BINBYTES: u8 = b'B';
    pub const BINBYTES8: u8 = 0x8e;
    pub const BYTEARRAY8: u8 = 0x96;
    pub const GLOBAL: u8 = b'c';
    pub const STACK_GLOBAL: u8 = 0x93;
    pub const EMPTY_TUPLE: u8 = b')';
    pub const TUPLE: u8 = b't';
    pub const TUPLE1: u8 = 0x85;
    pub const TUPLE3: u8 = 0x87;
    pub const EMPTY_LIST: u8 = b']';
    pub const LIST: u8 = b'l';
    pub const APPEND: u8 = b'a';
    pub const APPENDS: u8 = b'e';
    pub const EMPTY_DICT: u8 = b'}';
    pub const DICT: u8 = b'd';
    pub const SETITEM: u8 = b's';
    pub const SETITEMS: u8 = b'u';
    pub const EMPTY_SET: u8 = 0x8f;
    pub const ADDITEMS: u8 = 0x90;
    pub const FROZENSET: u8 = 0x91;
    pub const REDUCE: u8 = b'R';
    pub const BUILD: u8 = b'b';
    pub const NEWOBJ: u8 = 0x81;
    pub const NEWOBJ_EX: u8 = 0x92;
    pub const BINPERSID: u8 = b'Q';
    pub const BINPUT: u8 = b'q';
    pub const LONG_BINPUT: u8 = b'r';
    pub const MEMOIZE: u8 = 0x94;
    pub const BINGET: u8 = b'h';
    pub const LONG_BINGET: u8 = b'j';
}

use op::*;

pub type ObjId = usize;

#[derive(Debug)]
pub enum Object {
    None,
    /// Bools and floats occur (requires_grad, epoch metrics), but no reader needs their value.
    Bool,
    Int(i64),
    Float,
    Str(String),
    Tuple(Vec<ObjId>),
    List(Vec<ObjId>),
    Dict(Vec<(ObjId, ObjId)>),
    Global {
        module: String,
        name: String,
    },
    /// What REDUCE would have called; never called.
    Call {
        callable: ObjId,
        args: ObjId,
    },
    /// What NEWOBJ would have instantiated; never instantiated.
    Instance {
        class: ObjId,
    },
    PersistentId(ObjId),
    /// Bytes, sets, integers wider than 64 bits: nothing reads their content.
    Opaque,
}

/// What is wrong with a pickle; where it is wrong is reported beside it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PickleProblem {
    #[error("the pickle ends before STOP or inside an argument")]
    Truncated,
    #[error("unknown or unsupported opcode 0x{0:02x}")]
    UnknownOpcode(u8),
    #[error("unsupported pickle protocol {0}")]
    UnsupportedProtocol(u8),
    #[error("stack underflow")]
    StackUnderflow,
    #[error("no MARK to pop")]
    MissingMark,
    #[error("memo index {0} was never stored")]
    BadMemo(u64),
    #[error("odd number of items for a dict")]
    OddDictItems,
    #[error("string is not valid UTF-8")]
    InvalidUtf8,
    #[error("STACK_GLOBAL needs two strings")]
    StackGlobalNotStrings,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PickleFailure {
    /// Byte offset of the opcode that failed, within the pickle.
    pub offset: usize,
    pub problem: PickleProblem,
}

pub struct Pickle {
    objects: Vec<Object>,
    root: ObjId,
}

impl Pickle {
    pub fn root(&self) -> ObjId {
        self.root
    }

    pub fn get(&self, id: ObjId) -> &Object {
        &self.objects[id]
    }

    pub fn as_str(&self, id: ObjId) -> Option<&str> {
        match self.get(id) {
            Object::Str(s) => Some(s),
            _ => None,
        }
    }

    pub fn as_int(&self, id: ObjId) -> Option<i64> {
        match self.get(id) {
            Object::Int(i) => Some(*i),
            _ => None,
        }
    }

    pub fn as_tuple(&self, id: ObjId) -> Option<&[ObjId]> {
        match self.get(id) {
            Object::Tuple(items) => Some(items),
            _ => None,
        }
    }

    pub fn as_dict(&self, id: ObjId) -> Option<&[(ObjId, ObjId)]> {
        match self.get(id) {
            Object::Dict(items) => Some(items),
            _ => None,
        }
    }

    /// `(module, name)` if `id` is a GLOBAL.
    pub fn as_global(&self, id: ObjId) -> Option<(&str, &str)> {
        match self.get(id) {
            Object::Global { module, name } => Some((module, name)),
            _ => None,
        }
    }

    /// A short description for error messages.
    pub fn describe(&self, id: ObjId) -> String {
        let name_of = |id| match self.as_global(id) {
            Some((module, name)) => format!("{module}.{name}"),
            None => "a computed callable".to_string(),
        };
        match self.get(id) {
            Object::None => "None".into(),
            Object::Bool => "a bool".into(),
            Object::Int(_) => "an int".into(),
            Object::Float => "a float".into(),
            Object::Str(_) => "a string".into(),
            Object::Tuple(_) => "a tuple".into(),
            Object::List(_) => "a list".into(),
            Object::Dict(_) => "a dict".into(),
            Object::Global { .. } => format!("the global {}", name_of(id)),
            Object::Call { callable, .. } => format!("a call of {}", name_of(*callable)),
            Object::Instance { class } => format!("an instance of {}", name_of(*class)),
            Object::PersistentId(_) => "a persistent id".into(),
            Object::Opaque => "an unsupported object".into(),
        }
    }
}

pub fn parse(data: &[u8]) -> Result<Pickle, PickleFailure> {
    let mut machine =
        Machine { input: Input { data, pos: 0 }, objects: Vec::new(), stack: Vec::new(), marks: Vec::new(), memo: HashMap::new() };
    loop {
        let offset = machine.input.pos;
        let fail = |problem| PickleFailure { offset, problem };
        let opcode = machine.input.u8().map_err(fail)?;
        if let Some(root) = machine.step(opcode).map_err(fail)? {
            return Ok(Pickle { objects: machine.objects, root });
        }
    }
}

struct Input<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Input<'a> {
    /// Checks the claimed length against what is left before slicing, so a
    /// huge claimed length is just a truncation.
    fn take(&mut self, len: u64) -> Result<&'a [u8], PickleProblem> {
        let left = self.data.len() - self.pos;
        let len = usize::try_from(len).ok().filter(|&len| len <= left);
        let len = len.ok_or(PickleProblem::Truncated)?;
        let bytes = &self.data[self.pos..self.pos + len];
        self.pos += len;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], PickleProblem> {
        let bytes = self.take(N as u64)?;
        let mut array = [0; N];
        array.copy_from_slice(bytes);
        Ok(array)
    }

    fn u8(&mut self) -> Result<u8, PickleProblem> {
        Ok(self.array::<1>()?[0])
    }

    fn take_u8_len(&mut self) -> Result<&'a [u8], PickleProblem> {
        let len = self.u8()?;
        self.take(u64::from(len))
    }

    fn take_u32_len(&mut self) -> Result<&'a [u8], PickleProblem> {
        let len = self.u32()?;
        self.take(u64::from(len))
    }

    fn take_u64_len(&mut self) -> Result<&'a [u8], PickleProblem> {
        let len = self.u64()?;
        self.take(len)
    }

    fn u16(&mut self) -> Result<u16, PickleProblem> {
        self.array().map(u16::from_le_bytes)
    }

    fn u32(&mut self) -> Result<u32, PickleProblem> {
        self.array().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64, PickleProblem> {
        self.array().map(u64::from_le_bytes)
    }

    /// A newline-terminated UTF-8 line (GLOBAL's arguments).
    fn line(&mut self) -> Result<String, PickleProblem> {
        let rest = &self.data[self.pos..];
        let len = rest.iter().position(|&b| b == b'\n').ok_or(PickleProblem::Truncated)?;
        let line = self.take(len as u64 + 1)?;
        utf8(&line[..len])
    }
}

fn utf8(bytes: &[u8]) -> Result<String, PickleProblem> {
    String::from_utf8(bytes.to_vec()).map_err(|_| PickleProblem::InvalidUtf8)
}

/// Little-endian two's complement of any width; wider than 64 bits is opaque.
fn long(bytes: &[u8]) -> Object {
    if bytes.len() > 8 {
        return Object::Opaque;
    }
    let negative = bytes.last().is_some_and(|&b| b & 0x80 != 0);
    let mut le = [if negative { 0xff } else { 0 }; 8];
    le[..bytes.len()].copy_from_slice(bytes);
    Object::Int(i64::from_le_bytes(le))
}

struct Machine<'a> {
    input: Input<'a>,
    objects: Vec<Object>,
    stack: Vec<ObjId>,
    /// Stack heights at each MARK.
    marks: Vec<usize>,
    memo: HashMap<u64, ObjId>,
}

type Step = Result<Option<ObjId>, PickleProblem>;

impl Machine<'_> {
    /// Runs one opcode; returns the result object at STOP.
    fn step(&mut self, opcode: u8) -> Step {
        match opcode {
            STOP => return self.pop().map(Some),
            PROTO => self.proto()?,
            // Frames are only a read-ahead hint.
            FRAME => {
                self.input.u64()?;
            }
            MARK => self.marks.push(self.stack.len()),
            POP => {
                self.pop()?;
            }
            POP_MARK => {
                self.pop_mark()?;
            }
            DUP => self.stack.push(self.top()?),
            _ => return self.step_value(opcode),
        }
        Ok(None)
    }

    fn step_value(&mut self, opcode: u8) -> Step {
        let input = &mut self.input;
        let object = match opcode {
            NONE => Object::None,
            NEWTRUE | NEWFALSE => Object::Bool,
            BININT => Object::Int(i64::from(i32::from_le_bytes(input.array()?))),
            BININT1 => Object::Int(i64::from(input.u8()?)),
            BININT2 => Object::Int(i64::from(input.u16()?)),
            LONG1 => long(input.take_u8_len()?),
            LONG4 => long(input.take_u32_len()?),
            BINFLOAT => {
                input.array::<8>()?;
                Object::Float
            }
            SHORT_BINUNICODE => Object::Str(utf8(input.take_u8_len()?)?),
            BINUNICODE => Object::Str(utf8(input.take_u32_len()?)?),
            BINUNICODE8 => Object::Str(utf8(input.take_u64_len()?)?),
            // Python 2 str: torch never writes it, so lossy decoding will do.
            BINSTRING => Object::Str(lossy(input.take_u32_len()?)),
            SHORT_BINSTRING => Object::Str(lossy(input.take_u8_len()?)),
            SHORT_BINBYTES => opaque(input.take_u8_len()?),
            BINBYTES => opaque(input.take_u32_len()?),
            BINBYTES8 | BYTEARRAY8 => opaque(input.take_u64_len()?),
            GLOBAL => Object::Global { module: input.line()?, name: input.line()? },
            _ => return self.step_container(opcode),
        };
        self.push(object);
        Ok(None)
    }

    fn step_container(&mut self, opcode: u8) -> Step {
        let object = match opcode {
            EMPTY_TUPLE => Object::Tuple(Vec::new()),
            TUPLE1..=TUPLE3 => self.pop_tuple(usize::from(opcode - TUPLE1 + 1))?,
            TUPLE => Object::Tuple(self.pop_mark()?),
            EMPTY_LIST => Object::List(Vec::new()),
            LIST => Object::List(self.pop_mark()?),
            EMPTY_DICT => Object::Dict(Vec::new()),
            DICT => Object::Dict(pairs(self.pop_mark()?)?),
            EMPTY_SET => Object::Opaque,
            FROZENSET => opaque(&self.pop_mark()?),
            STACK_GLOBAL => self.stack_global()?,
            REDUCE => self.reduce()?,
            NEWOBJ => self.new_object(1)?,
            NEWOBJ_EX => self.new_object(2)?,
            BINPERSID => Object::PersistentId(self.pop()?),
            _ => return self.step_update(opcode),
        };
        self.push(object);
        Ok(None)
    }

    /// Opcodes that change existing objects or the memo.
    fn step_update(&mut self, opcode: u8) -> Step {
        match opcode {
            APPEND => {
                let item = self.pop()?;
                self.extend_list(vec![item])?;
            }
            APPENDS => {
                let items = self.pop_mark()?;
                self.extend_list(items)?;
            }
            SETITEM => {
                let value = self.pop()?;
                let key = self.pop()?;
                self.extend_dict(vec![(key, value)])?;
            }
            SETITEMS => {
                let items = pairs(self.pop_mark()?)?;
                self.extend_dict(items)?;
            }
            ADDITEMS => {
                self.pop_mark()?;
                self.top()?;
            }
            // The state (e.g. OrderedDict._metadata) is not needed.
            BUILD => {
                self.pop()?;
                self.top()?;
            }
            BINPUT => {
                let index = self.input.u8()?;
                self.memoize(u64::from(index))?;
            }
            LONG_BINPUT => {
                let index = self.input.u32()?;
                self.memoize(u64::from(index))?;
            }
            MEMOIZE => self.memoize(self.memo.len() as u64)?,
            BINGET => {
                let index = self.input.u8()?;
                self.recall(u64::from(index))?;
            }
            LONG_BINGET => {
                let index = self.input.u32()?;
                self.recall(u64::from(index))?;
            }
            _ => return Err(PickleProblem::UnknownOpcode(opcode)),
        }
        Ok(None)
    }

    fn proto(&mut self) -> Result<(), PickleProblem> {
        match self.input.u8()? {
            0..=5 => Ok(()),
            version => Err(PickleProblem::UnsupportedProtocol(version)),
        }
    }

    fn push(&mut self, object: Object) {
        self.objects.push(object);
        self.stack.push(self.objects.len() - 1);
    }

    /// The stack above the innermost MARK is all that may be popped.
    fn floor(&self) -> usize {
        self.marks.last().copied().unwrap_or(0)
    }

    fn pop(&mut self) -> Result<ObjId, PickleProblem> {
        if self.stack.len() <= self.floor() {
            return Err(PickleProblem::StackUnderflow);
        }
        self.stack.pop().ok_or(PickleProblem::StackUnderflow)
    }

    fn top(&self) -> Result<ObjId, PickleProblem> {
        match self.stack.last() {
            Some(&id) if self.stack.len() > self.floor() => Ok(id),
            _ => Err(PickleProblem::StackUnderflow),
        }
    }

    fn pop_mark(&mut self) -> Result<Vec<ObjId>, PickleProblem> {
        let height = self.marks.pop().ok_or(PickleProblem::MissingMark)?;
        Ok(self.stack.split_off(height))
    }

    fn pop_tuple(&mut self, len: usize) -> Result<Object, PickleProblem> {
        let mut items = (0..len).map(|_| self.pop()).collect::<Result<Vec<_>, _>>()?;
        items.reverse();
        Ok(Object::Tuple(items))
    }

    fn stack_global(&mut self) -> Result<Object, PickleProblem> {
        let name = self.pop()?;
        let module = self.pop()?;
        match (&self.objects[module], &self.objects[name]) {
            (Object::Str(module), Object::Str(name)) => Ok(Object::Global { module: module.clone(), name: name.clone() }),
            _ => Err(PickleProblem::StackGlobalNotStrings),
        }
    }

    /// `OrderedDict()` becomes an empty dict so SETITEMS can fill it; any
    /// other call is only recorded.
    fn reduce(&mut self) -> Result<Object, PickleProblem> {
        let args = self.pop()?;
        let callable = self.pop()?;
        let is_ordered_dict = matches!(&self.objects[callable],
            Object::Global { module, name } if module == "collections" && name == "OrderedDict");
        let no_args = matches!(&self.objects[args], Object::Tuple(items) if items.is_empty());
        if is_ordered_dict && no_args {
            Ok(Object::Dict(Vec::new()))
        } else {
            Ok(Object::Call { callable, args })
        }
    }

    /// NEWOBJ pops (class, args), NEWOBJ_EX also kwargs.
    fn new_object(&mut self, arg_count: usize) -> Result<Object, PickleProblem> {
        for _ in 0..arg_count {
            self.pop()?;
        }
        Ok(Object::Instance { class: self.pop()? })
    }

    /// Appending to anything but a list (e.g. a placeholder for a custom
    /// container) is accepted and dropped.
    fn extend_list(&mut self, items: Vec<ObjId>) -> Result<(), PickleProblem> {
        let top = self.top()?;
        if let Object::List(list) = &mut self.objects[top] {
            list.extend(items);
        }
        Ok(())
    }

    fn extend_dict(&mut self, items: Vec<(ObjId, ObjId)>) -> Result<(), PickleProblem> {
        let top = self.top()?;
        if let Object::Dict(dict) = &mut self.objects[top] {
            dict.extend(items);
        }
        Ok(())
    }

    fn memoize(&mut self, index: u64) -> Result<(), PickleProblem> {
        let top = self.top()?;
        self.memo.insert(index, top);
        Ok(())
    }

    fn recall(&mut self, index: u64) -> Result<(), PickleProblem> {
        let id = *self.memo.get(&index).ok_or(PickleProblem::BadMemo(index))?;
        self.stack.push(id);
        Ok(())
    }
}

fn pairs(items: Vec<ObjId>) -> Result<Vec<(ObjId, ObjId)>, PickleProblem> {
    if !items.len().is_multiple_of(2) {
        return Err(PickleProblem::OddDictItems);
    }
    Ok(items.chunks_exact(2).map(|pair| (pair[0], pair[1])).collect())
}

fn lossy(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// For content that nothing reads (bytes, frozenset items).
fn opaque<T>(_content: &[T]) -> Object {
    Object::Opaque
}
