//! The section and symbol tables of a 32-bit little-endian ELF file (what `size -A` and
//! `nm -S` read), and what they say about a bare-metal image's memory: flash holds every
//! allocated section with contents (the vector table, `.text`, `.rodata`, and `.data`'s load
//! image); static RAM holds every allocated writable section (`.data`, `.bss`, `.uninit`).
//! The stack is no section: cortex-m-rt puts it at the top of RAM, outside these figures.

/// SHT_SYMTAB.
const SHT_SYMTAB: u32 = 2;
/// SHT_NOBITS: no bytes in the file (`.bss`).
const SHT_NOBITS: u32 = 8;
/// SHF_WRITE.
const SHF_WRITE: u32 = 0x1;
/// SHF_ALLOC: occupies memory at run time.
const SHF_ALLOC: u32 = 0x2;

/// One section header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Section {
    /// Name (`.text`).
    pub name: String,
    /// `sh_type`.
    pub kind: u32,
    /// `sh_flags`.
    pub flags: u32,
    /// Run-time address.
    pub addr: u32,
    /// Size \[bytes\].
    pub size: u32,
    offset: u32,
    link: u32,
}

impl Section {
    /// Occupies memory at run time.
    pub fn is_alloc(&self) -> bool {
        self.flags & SHF_ALLOC != 0
    }

    /// Stored in flash: allocated, with contents in the file.
    pub fn in_flash(&self) -> bool {
        self.is_alloc() && self.kind != SHT_NOBITS
    }

    /// In static RAM: allocated and writable.
    pub fn in_ram(&self) -> bool {
        self.is_alloc() && self.flags & SHF_WRITE != 0
    }
}

/// One symbol with a size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Symbol {
    /// Name as linked (mangled).
    pub name: String,
    /// Address (Thumb functions have bit 0 set).
    pub addr: u32,
    /// Size \[bytes\].
    pub size: u32,
    /// Index of its section.
    pub section: u16,
}

/// A parsed ELF file's tables.
#[derive(Debug, Clone)]
pub struct Elf {
    /// Every section, in header order.
    pub sections: Vec<Section>,
    /// Every symbol with a non-zero size.
    pub symbols: Vec<Symbol>,
}

fn u16_at(b: &[u8], at: usize) -> Result<u16, String> {
    b.get(at..at + 2)
        .map(|s| u16::from_le_bytes([s[0], s[1]]))
        .ok_or_else(|| format!("ELF truncated at byte {at}"))
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, String> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("ELF truncated at byte {at}"))
}

/// The NUL-terminated string at `at` in the string table `table`.
fn c_str(b: &[u8], table: &Section, at: u32) -> Result<String, String> {
    let start = table.offset as usize + at as usize;
    let end = table.offset as usize + table.size as usize;
    let bytes = b
        .get(start..end)
        .ok_or_else(|| format!("string {at} outside its table"))?;
    let len = bytes.iter().position(|&c| c == 0).unwrap_or(bytes.len());
    Ok(String::from_utf8_lossy(&bytes[..len]).into_owned())
}

impl Elf {
    /// Parses `bytes`, a 32-bit little-endian ELF file.
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        if bytes.get(0..4) != Some(b"\x7fELF") {
            return Err("not an ELF file".into());
        }
        if bytes[4] != 1 || bytes[5] != 1 {
            return Err("not a 32-bit little-endian ELF file".into());
        }
        let shoff = u32_at(bytes, 0x20)? as usize;
        let shentsize = usize::from(u16_at(bytes, 0x2E)?);
        let shnum = usize::from(u16_at(bytes, 0x30)?);
        let shstrndx = usize::from(u16_at(bytes, 0x32)?);
        if shentsize < 40 {
            return Err(format!("section header entries of {shentsize} bytes"));
        }
        let mut raw = Vec::with_capacity(shnum);
        for i in 0..shnum {
            let h = shoff + i * shentsize;
            raw.push((
                u32_at(bytes, h)?,
                Section {
                    name: String::new(),
                    kind: u32_at(bytes, h + 4)?,
                    flags: u32_at(bytes, h + 8)?,
                    addr: u32_at(bytes, h + 12)?,
                    offset: u32_at(bytes, h + 16)?,
                    size: u32_at(bytes, h + 20)?,
                    link: u32_at(bytes, h + 24)?,
                },
            ));
        }
        let names = raw
            .get(shstrndx)
            .map(|(_, s)| s.clone())
            .ok_or("no section-name table")?;
        let mut sections = Vec::with_capacity(shnum);
        for (name, mut s) in raw {
            s.name = c_str(bytes, &names, name)?;
            sections.push(s);
        }
        let symbols = match sections.iter().find(|s| s.kind == SHT_SYMTAB) {
            Some(table) => Self::symbols(bytes, table, &sections)?,
            None => Vec::new(),
        };
        Ok(Self { sections, symbols })
    }

    fn symbols(bytes: &[u8], table: &Section, sections: &[Section]) -> Result<Vec<Symbol>, String> {
        let strings = sections
            .get(table.link as usize)
            .ok_or("the symbol table names no string table")?;
        let mut out = Vec::new();
        for i in 0..table.size as usize / 16 {
            let e = table.offset as usize + 16 * i;
            let size = u32_at(bytes, e + 8)?;
            if size == 0 {
                continue;
            }
            out.push(Symbol {
                name: c_str(bytes, strings, u32_at(bytes, e)?)?,
                addr: u32_at(bytes, e + 4)?,
                size,
                section: u16_at(bytes, e + 14)?,
            });
        }
        Ok(out)
    }

    /// The size of the section named `name` (0 when absent).
    pub fn section_size(&self, name: &str) -> u32 {
        self.sections
            .iter()
            .filter(|s| s.name == name)
            .map(|s| s.size)
            .sum()
    }

    /// Flash \[bytes\]: every allocated section with contents.
    pub fn flash_bytes(&self) -> u64 {
        self.sections
            .iter()
            .filter(|s| s.in_flash())
            .map(|s| u64::from(s.size))
            .sum()
    }

    /// Static RAM \[bytes\]: every allocated writable section (the stack not included).
    pub fn ram_bytes(&self) -> u64 {
        self.sections
            .iter()
            .filter(|s| s.in_ram())
            .map(|s| u64::from(s.size))
            .sum()
    }

    /// The allocated sections of non-zero size, in header order: (name, size, flash, RAM).
    pub fn memory_sections(&self) -> Vec<(String, u32, bool, bool)> {
        self.sections
            .iter()
            .filter(|s| s.is_alloc() && s.size > 0)
            .map(|s| (s.name.clone(), s.size, s.in_flash(), s.in_ram()))
            .collect()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A minimal ELF32 LE file: null, .text (flash), .data (flash and RAM), .bss (RAM),
    /// .comment (not allocated), .symtab with two sized symbols, .strtab, .shstrtab.
    pub(crate) fn tiny_elf() -> Vec<u8> {
        let shstrtab = b"\0.text\0.data\0.bss\0.comment\0.symtab\0.strtab\0.shstrtab\0";
        let name = |s: &str| {
            let needle = format!("{s}\0");
            shstrtab
                .windows(needle.len())
                .position(|w| w == needle.as_bytes())
                .unwrap() as u32
        };
        let strtab = b"\0_ZN10cbfly_core3foo17h0123456789abcdefE\0memcpy\0";
        let mut symtab = vec![0u8; 16]; // the null symbol
        for (n, addr, size, shndx) in [(1u32, 0x101u32, 40u32, 1u16), (41, 0x200, 8, 1)] {
            symtab.extend(n.to_le_bytes());
            symtab.extend(addr.to_le_bytes());
            symtab.extend(size.to_le_bytes());
            symtab.extend([0x12, 0]);
            symtab.extend(shndx.to_le_bytes());
        }
        // A zero-size symbol is skipped.
        symtab.extend([0u8; 16]);
        let mut file = vec![0u8; 52];
        file[0..4].copy_from_slice(b"\x7fELF");
        file[4] = 1;
        file[5] = 1;
        let blob = |data: &[u8], file: &mut Vec<u8>| {
            let at = file.len() as u32;
            file.extend_from_slice(data);
            at
        };
        let text_at = blob(&[0u8; 100], &mut file);
        let data_at = blob(&[0u8; 12], &mut file);
        let comment_at = blob(b"rustc\0", &mut file);
        let symtab_at = blob(&symtab, &mut file);
        let strtab_at = blob(strtab, &mut file);
        let shstrtab_at = blob(shstrtab, &mut file);
        let shoff = file.len() as u32;
        // (name, type, flags, addr, offset, size, link)
        let headers = [
            (0, 0, 0, 0, 0, 0, 0),
            (name(".text"), 1, 0x6, 0, text_at, 100, 0),
            (name(".data"), 1, 0x3, 0x2000_0000, data_at, 12, 0),
            (name(".bss"), 8, 0x3, 0x2000_000C, 0, 300, 0),
            (name(".comment"), 1, 0x30, 0, comment_at, 6, 0),
            (name(".symtab"), 2, 0, 0, symtab_at, symtab.len() as u32, 6),
            (name(".strtab"), 3, 0, 0, strtab_at, strtab.len() as u32, 0),
            (
                name(".shstrtab"),
                3,
                0,
                0,
                shstrtab_at,
                shstrtab.len() as u32,
                0,
            ),
        ];
        for (n, kind, flags, addr, offset, size, link) in headers {
            for v in [n, kind, flags, addr, offset, size, link, 0, 4, 0] {
                file.extend(v.to_le_bytes());
            }
        }
        file[0x20..0x24].copy_from_slice(&shoff.to_le_bytes());
        file[0x2E..0x30].copy_from_slice(&40u16.to_le_bytes());
        file[0x30..0x32].copy_from_slice(&(headers.len() as u16).to_le_bytes());
        file[0x32..0x34].copy_from_slice(&7u16.to_le_bytes());
        file
    }

    #[test]
    fn sections_are_classified_into_flash_and_ram() {
        let elf = Elf::parse(&tiny_elf()).unwrap();
        let names: Vec<&str> = elf.sections.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "",
                ".text",
                ".data",
                ".bss",
                ".comment",
                ".symtab",
                ".strtab",
                ".shstrtab"
            ]
        );
        // .text + .data's load image; .bss has no bytes in flash, .comment is not allocated.
        assert_eq!(elf.flash_bytes(), 112);
        assert_eq!(elf.ram_bytes(), 312);
        assert_eq!(elf.section_size(".bss"), 300);
        assert_eq!(elf.section_size(".rodata"), 0);
        assert_eq!(
            elf.memory_sections(),
            [
                (".text".to_string(), 100, true, false),
                (".data".to_string(), 12, true, true),
                (".bss".to_string(), 300, false, true),
            ]
        );
    }

    #[test]
    fn sized_symbols_are_read_with_their_names() {
        let elf = Elf::parse(&tiny_elf()).unwrap();
        assert_eq!(elf.symbols.len(), 2);
        assert_eq!(
            elf.symbols[0].name,
            "_ZN10cbfly_core3foo17h0123456789abcdefE"
        );
        assert_eq!((elf.symbols[0].addr, elf.symbols[0].size), (0x101, 40));
        assert_eq!(elf.symbols[1].name, "memcpy");
        assert_eq!(elf.symbols[1].section, 1);
    }

    #[test]
    fn other_files_are_refused() {
        assert!(Elf::parse(b"#!/bin/sh\n").is_err());
        let mut elf64 = tiny_elf();
        elf64[4] = 2;
        assert!(Elf::parse(&elf64).is_err());
        let truncated = &tiny_elf()[..60];
        assert!(Elf::parse(truncated).is_err());
    }
}
