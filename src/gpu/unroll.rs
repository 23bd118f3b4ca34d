//! Unrolls the generated kernels' loops over the Q lattice directions (a text pass over the
//! WGSL that `super::shadergen` emits): `for (var i = A; i < Q; i++) { body }` becomes the
//! Q − A bodies in order, each in its own block with `i` replaced by the literal direction.
//! The operations and their order are unchanged, so the arithmetic is the loop's.
//!
//! Why: lavapipe (llvmpipe) keeps a loop over a per-invocation `array<real, 9>` indexed by the
//! loop variable (`f[OPP[i]]`, `feq[i]`) as a loop, so every access is a dynamic index into
//! per-lane memory. Measured on the shipped single channel (80 × 100, 47 moving discs,
//! 2 rocks; lavapipe on the 2-core VM, one dispatch timed alone, 40 in one submission): the
//! covered-cell pass 3.1–3.2 ms per dispatch with the loops, 0.48–1.0 ms unrolled. Hardware
//! GPU compilers unroll such loops themselves; there the pass changes nothing.

/// The loops' header: `for (var <v> = <a>u; <v> < <q>u; <v>++) {` (or `< Q;`, the generated
/// header's direction count); returns the variable, the
/// first direction and the header's length when `s` starts with one over `q` directions.
fn header(s: &str, q: usize) -> Option<(&str, usize, usize)> {
    let rest = s.strip_prefix("for (var ")?;
    let v_end = rest.find(" = ")?;
    let v = &rest[..v_end];
    if v.is_empty() || !v.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return None;
    }
    let rest = &rest[v_end + 3..];
    let a_end = rest.find("u; ")?;
    let a: usize = rest[..a_end].parse().ok()?;
    // Over the q directions: the literal or the header's constant Q.
    let literal = format!("u; {v} < {q}u; {v}++) {{");
    let named = format!("u; {v} < Q; {v}++) {{");
    let rest = &rest[a_end..];
    let rest = rest
        .strip_prefix(&literal)
        .or_else(|| rest.strip_prefix(&named))?;
    Some((v, a, s.len() - rest.len()))
}

/// The length of the block body that starts at `s` (after its `{`), up to its closing `}`.
fn body_len(s: &str) -> Option<usize> {
    let mut depth = 1usize;
    for (k, c) in s.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return Some(k);
                }
            }
            _ => {}
        }
    }
    None
}

/// `body` with every whole identifier `v` replaced by `with`.
fn substitute(body: &str, v: &str, with: &str) -> String {
    let mut out = String::with_capacity(body.len());
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut String| {
        out.push_str(if word == v { with } else { word });
        word.clear();
    };
    for c in body.chars() {
        if c.is_ascii_alphanumeric() || c == '_' {
            word.push(c);
        } else {
            flush(&mut word, &mut out);
            out.push(c);
        }
    }
    flush(&mut word, &mut out);
    out
}

/// Whether `body` leaves its iteration early (then the loop is kept).
fn jumps(body: &str) -> bool {
    body.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .any(|w| w == "break" || w == "continue" || w == "return")
}

/// Every loop over the `q` directions in `src` unrolled (innermost bodies included, since
/// each copy is unrolled again).
pub fn unroll_direction_loops(src: &str, q: usize) -> String {
    let mut out = String::with_capacity(src.len() * 2);
    let mut rest = src;
    while let Some(at) = rest.find("for (var ") {
        out.push_str(&rest[..at]);
        let tail = &rest[at..];
        let parsed = header(tail, q).and_then(|(v, a, len)| {
            let n = body_len(&tail[len..])?;
            Some((v, a, len, n))
        });
        match parsed {
            Some((v, a, len, n)) if !jumps(&tail[len..len + n]) => {
                let body = &tail[len..len + n];
                let copies: Vec<String> = (a..q)
                    .map(|d| format!("{{{}}}", substitute(body, v, &format!("{d}u"))))
                    .collect();
                out.push_str(&unroll_direction_loops(&copies.join("\n"), q));
                rest = &tail[len + n + 1..];
            }
            _ => {
                out.push_str("for (var ");
                rest = &tail["for (var ".len()..];
            }
        }
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unrolls_in_order_with_the_direction_substituted() {
        let src = "a;\n    for (var i = 1u; i < 3u; i++) {\n        s += f[i] * wi;\n    }\nb;";
        let out = unroll_direction_loops(src, 3);
        assert_eq!(
            out,
            "a;\n    {\n        s += f[1u] * wi;\n    }\n{\n        s += f[2u] * wi;\n    }\nb;"
        );
    }

    #[test]
    fn nested_blocks_other_bounds_and_jumps_are_kept_right() {
        // A nested block stays inside its copy; another bound and an early exit are not
        // unrolled.
        let src = "for (var k = 0u; k < 2u; k++) { if (x) { y[k] = k; } }";
        assert_eq!(
            unroll_direction_loops(src, 2),
            "{ if (x) { y[0u] = 0u; } }\n{ if (x) { y[1u] = 1u; } }"
        );
        let other = "for (var k = 0u; k < n; k++) { y[k] = 0; }";
        assert_eq!(unroll_direction_loops(other, 2), other);
        let early = "for (var k = 0u; k < 2u; k++) { if (y[k] > 0) { break; } }";
        assert_eq!(unroll_direction_loops(early, 2), early);
    }

    #[test]
    fn inner_loops_unroll_too() {
        let src =
            "for (var i = 0u; i < 2u; i++) { for (var j = 0u; j < 2u; j++) { m[i][j] = 0; } }";
        let out = unroll_direction_loops(src, 2);
        assert!(!out.contains("for ("), "{out}");
        for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            assert!(out.contains(&format!("m[{i}u][{j}u] = 0;")), "{out}");
        }
    }
}
