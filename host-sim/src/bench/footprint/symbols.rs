//! Flash by component: each sized symbol of the image's flash sections is attributed to the
//! crate its mangled name starts with (Rust's legacy `_ZN…` and v0 `_R…` manglings; for
//! `<T as Trait>::f` the crate of `T`), unmangled runtime symbols to the crate that provides
//! them, and unnamed constants (`.Lanon.*`: string literals, tables) to "constants".
//! With fat LTO a function inlined into another counts for the crate of the function that
//! remains, so this says where the linked code sits, not whose source it came from.

use std::collections::BTreeMap;

use super::elf::Elf;

/// The crate at the root of a mangled Rust symbol's path, if it is one.
pub fn crate_of(symbol: &str) -> Option<&str> {
    let s = symbol.strip_prefix(".Lswitch.table.").unwrap_or(symbol);
    if let Some(rest) = s.strip_prefix("_ZN") {
        legacy_crate(rest)
    } else if let Some(rest) = s.strip_prefix("_R") {
        v0_crate(rest)
    } else {
        None
    }
}

/// `<len><ident>…`: the first identifier, and inside a `<T as Trait>` one, `T`'s crate.
fn legacy_crate(s: &str) -> Option<&str> {
    let digits = s.bytes().take_while(u8::is_ascii_digit).count();
    let len: usize = s[..digits].parse().ok()?;
    let mut ident = s.get(digits..(digits + len).min(s.len()))?;
    ident = ident.strip_prefix('_').unwrap_or(ident);
    // Leading `<`, `&`, `*`, `[`, `mut `, as the legacy scheme escapes them.
    loop {
        let before = ident;
        for p in ["$LT$", "$RF$", "$BP$", "$u5b$", "mut$u20$", "const$u20$"] {
            ident = ident.strip_prefix(p).unwrap_or(ident);
        }
        if ident == before {
            break;
        }
    }
    let end = ident
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(ident.len());
    let name = &ident[..end];
    // A lone generic parameter (`<T as …>`) names no crate.
    let generic = name.len() == 1 && name.as_bytes()[0].is_ascii_uppercase();
    (!name.is_empty() && !generic).then_some(name)
}

/// v0: skips the path tags down to the first crate root `C[s<hash>_]<len><ident>`.
fn v0_crate(s: &str) -> Option<&str> {
    let b = s.as_bytes();
    let mut i = 0;
    loop {
        match *b.get(i)? {
            // Nested path: `N` and its namespace letter.
            b'N' => i += 2,
            // Generic arguments follow the path.
            b'I' => i += 1,
            // Inherent and trait impls: `M`/`X` and an optional disambiguator `s<base62>_`.
            b'M' | b'X' => {
                i += 1;
                if b.get(i) == Some(&b's') {
                    i += s[i..].find('_')? + 1;
                }
            }
            b'C' => {
                i += 1;
                if b.get(i) == Some(&b's') {
                    i += s[i..].find('_')? + 1;
                }
                let digits = s[i..].bytes().take_while(u8::is_ascii_digit).count();
                let len: usize = s[i..i + digits].parse().ok()?;
                let start = i + digits + usize::from(b.get(i + digits) == Some(&b'_'));
                return s.get(start..start + len);
            }
            _ => return None,
        }
    }
}

/// The component a symbol's bytes are counted under.
pub fn component(symbol: &str) -> String {
    if symbol.starts_with(".Lanon.") {
        return "constants".into();
    }
    match crate_of(symbol) {
        Some(krate) => match krate {
            "cbfly_core" => "cbfly-core".into(),
            "cbfly_runtime" => "cbfly-runtime".into(),
            "cbfly_link" => "cbfly-link".into(),
            "compiler_builtins" => "compiler-builtins".into(),
            "cortex_m" | "cortex_m_rt" => "cortex-m-rt".into(),
            "cbfly_footprint" => "the image's loop".into(),
            other => other.into(),
        },
        None if symbol.starts_with("__aeabi_")
            || ["memcpy", "memmove", "memset", "memcmp", "bcmp"].contains(&symbol) =>
        {
            "compiler-builtins".into()
        }
        None if symbol.starts_with("__")
            || ["Reset", "HardFault", "DefaultHandler", "DefaultPreInit"]
                .iter()
                .any(|p| symbol.starts_with(p)) =>
        {
            "cortex-m-rt".into()
        }
        None => "other".into(),
    }
}

/// Flash bytes by component, largest first, with what no sized symbol covers (alignment
/// padding, code without a size) as "unattributed"; the total is the image's flash.
pub fn flash_by_component(elf: &Elf) -> Vec<(String, u64)> {
    let flash: Vec<bool> = elf.sections.iter().map(|s| s.in_flash()).collect();
    let mut seen = std::collections::HashSet::new();
    let mut by: BTreeMap<String, u64> = BTreeMap::new();
    for s in &elf.symbols {
        if !flash.get(usize::from(s.section)).copied().unwrap_or(false) {
            continue;
        }
        // Aliases (two names at one address) count once; Thumb sets bit 0 of a function's.
        if seen.insert((s.addr & !1, s.size)) {
            *by.entry(component(&s.name)).or_default() += u64::from(s.size);
        }
    }
    let attributed: u64 = by.values().sum();
    let mut v: Vec<(String, u64)> = by.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    let rest = elf.flash_bytes().saturating_sub(attributed);
    if rest > 0 {
        v.push(("unattributed".into(), rest));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legacy_names_give_their_first_crate_or_the_self_type_s() {
        assert_eq!(
            crate_of("_ZN10cbfly_core7barrier6filter26BarrierFilter$LT$T$C$_$GT$5apply17h520aE"),
            Some("cbfly_core")
        );
        assert_eq!(
            crate_of("_ZN70_$LT$cbfly_link..messages..Attitude$u20$as$u20$cbfly_link..Message$GT$13write_payload17hE"),
            Some("cbfly_link")
        );
        assert_eq!(
            crate_of("_ZN4libm4math4sinf4sinf17h5a6a997df904d0e3E"),
            Some("libm")
        );
        assert_eq!(
            crate_of(".Lswitch.table._ZN73_$LT$cbfly_runtime..flight..ConfigError$u20$as$u20$core..fmt..Display$GT$3fmt17hE"),
            Some("cbfly_runtime")
        );
        assert_eq!(
            crate_of("_ZN45_$LT$$RF$T$u20$as$u20$core..fmt..Display$GT$3fmt17hE"),
            None
        );
        assert_eq!(crate_of("_ZN"), None);
    }

    #[test]
    fn v0_names_give_their_crate_root() {
        assert_eq!(
            crate_of("_RNvNtCs7ldSeZOOJos_4core9panicking19assert_failed_inner"),
            Some("core")
        );
        assert_eq!(
            crate_of("_RINvNtNtCs7ldSeZOOJos_4core3fmt5float29float_to_decimal_common_exactfEB6_"),
            Some("core")
        );
        assert_eq!(
            crate_of("_RNvMsa_NtCs7ldSeZOOJos_4core3fmtNtB5_9Formatter19pad_formatted_parts"),
            Some("core")
        );
        assert_eq!(crate_of("_RNvC7mycrate3foo"), Some("mycrate"));
        assert_eq!(crate_of("_RYbNvC4core3foo"), None);
    }

    #[test]
    fn runtime_symbols_and_constants_have_their_groups() {
        assert_eq!(component("__aeabi_dmul"), "compiler-builtins");
        assert_eq!(component("memcpy"), "compiler-builtins");
        assert_eq!(component("__RESET_VECTOR"), "cortex-m-rt");
        assert_eq!(component("Reset"), "cortex-m-rt");
        assert_eq!(
            component(".Lanon.d3459ba7e4a7d4807b51069121e25fcf.205"),
            "constants"
        );
        assert_eq!(
            component("_ZN15cbfly_footprint5image4main17hE"),
            "the image's loop"
        );
        assert_eq!(component("_ZN8nalgebra4base3foo17hE"), "nalgebra");
        assert_eq!(component("frobnicate"), "other");
    }

    #[test]
    fn the_components_add_up_to_the_flash() {
        let elf = Elf::parse(&super::super::elf::tests::tiny_elf()).unwrap();
        let v = flash_by_component(&elf);
        assert_eq!(
            v,
            [
                ("cbfly-core".to_string(), 40),
                ("compiler-builtins".to_string(), 8),
                ("unattributed".to_string(), 64),
            ]
        );
        assert_eq!(v.iter().map(|(_, b)| b).sum::<u64>(), elf.flash_bytes());
    }
}
