//! Experimental designs in coded units, rows = runs, in a deterministic standard order.
//!
//! Standard order is the one of Design-Expert, Minitab and pyDOE3: in a two-level factorial the first
//! factor alternates fastest (−, +, −, +, …). Central composite designs follow pyDOE3's `ccdesign`
//! layout: factorial runs, their centre points, then the axial pairs (−α, +α per factor), then the
//! axial centre points. Box–Behnken designs list their blocks in the classical order with a 2² or 2³
//! factorial (first factor of the block fastest) in each, then the centre points.

use super::{factor_letter, invalid, letter_index, Result, MAX_FACTORS};
use serde::Serialize;

/// What kind of design a [`Design`] is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum DesignKind {
    /// Two-level full factorial 2^k.
    FullFactorial,
    /// Full factorial with any number of levels per factor.
    GeneralFactorial,
    /// Two-level fractional factorial 2^(k−p).
    FractionalFactorial,
    /// Central composite design.
    CentralComposite {
        /// Where the axial points are.
        face: CcdFace,
    },
    /// Plackett–Burman screening design.
    PlackettBurman,
    /// Box–Behnken design.
    BoxBehnken,
}

/// The role of a run in its design (Design-Expert's "Space Type").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum PointType {
    /// A factorial (corner) point, or any run of a factorial or screening design.
    Factorial,
    /// An axial (star) point of a central composite design.
    Axial,
    /// An edge mid-point of a Box–Behnken design.
    Edge,
    /// A centre point.
    Centre,
}

/// The fraction of a 2^(k−p) design: its generators, defining relation and resolution.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fraction {
    /// The generators as given, normalised, e.g. `D = ABC`.
    pub generators: Vec<String>,
    /// The words of the defining relation `I = …` (all 2^p − 1 of them, shortest first), with sign,
    /// e.g. `ABCD` or `-ABCE`.
    pub defining_relation: Vec<String>,
    /// The resolution: the length of the shortest word.
    pub resolution: u32,
    /// The words as (factor bit mask, sign).
    #[serde(skip)]
    words: Vec<(u32, i8)>,
}

impl Fraction {
    /// The effects aliased with `effect` (e.g. `"A"` or `"AB"`), with sign, of at most `max_order`
    /// letters, shortest first. `I` (or an empty string) gives the defining relation itself.
    pub fn aliases_of(&self, effect: &str, max_order: usize) -> Result<Vec<String>> {
        let mut mask = 0u32;
        for c in effect.chars().filter(|c| !c.is_whitespace()) {
            if c == 'I' {
                continue;
            }
            let i = letter_index(c)
                .ok_or_else(|| invalid("effect", format!("{effect:?}: {c:?} is not a factor letter")))?;
            mask ^= 1 << i;
        }
        let mut out: Vec<(u32, i8)> = self
            .words
            .iter()
            .map(|&(w, s)| (w ^ mask, s))
            .filter(|&(w, _)| w != 0 && w.count_ones() as usize <= max_order)
            .collect();
        out.sort_by_key(|&(w, _)| (w.count_ones(), std::cmp::Reverse(w.reverse_bits())));
        Ok(out.into_iter().map(|(w, s)| word_name(w, s)).collect())
    }
}

/// The name of a word: its letters in order, `-` in front for a negative sign.
fn word_name(mask: u32, sign: i8) -> String {
    let letters: String = (0..32).filter(|i| mask & (1 << i) != 0).map(factor_letter).collect();
    if sign < 0 {
        format!("-{letters}")
    } else {
        letters
    }
}

/// A design: its runs in coded units and what they are.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Design {
    /// The kind of design.
    pub kind: DesignKind,
    /// Number of factors k.
    pub factors: usize,
    /// The runs: `runs[i][j]` is the coded level of factor j in run i.
    pub runs: Vec<Vec<f64>>,
    /// The role of each run.
    pub point_types: Vec<PointType>,
    /// The axial distance α of a central composite design (relative to factorial points at ±1; for
    /// an inscribed design the factorial points are at ±1/α and the axial ones at ±1).
    pub alpha: Option<f64>,
    /// The fraction of a fractional factorial design, or of the core of a central composite.
    pub fraction: Option<Fraction>,
}

impl Design {
    /// Number of runs.
    pub fn len(&self) -> usize {
        self.runs.len()
    }

    /// Whether the design has no runs.
    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// The runs in actual units.
    pub fn to_actual(&self, factors: &[Factor]) -> Result<Vec<Vec<f64>>> {
        to_actual(&self.runs, factors)
    }

    /// Number of runs of a given type.
    pub fn count(&self, point: PointType) -> usize {
        self.point_types.iter().filter(|&&p| p == point).count()
    }
}

/// A factor with its name and the actual values of its low (coded −1) and high (coded +1) levels.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Factor {
    /// Name, carrying the unit when not SI (e.g. `surface energy (J/m²)`).
    pub name: String,
    /// Actual value at coded −1.
    pub low: f64,
    /// Actual value at coded +1.
    pub high: f64,
}

impl Factor {
    /// A factor; `low < high`, both finite.
    pub fn new(name: impl Into<String>, low: f64, high: f64) -> Result<Factor> {
        let name = name.into();
        if !(low.is_finite() && high.is_finite() && low < high) {
            return Err(invalid(
                format!("factor {name:?} range"),
                format!("low = {low}, high = {high}: expected finite low < high"),
            ));
        }
        Ok(Factor { name, low, high })
    }

    /// The centre (coded 0) in actual units.
    pub fn mid(&self) -> f64 {
        0.5 * (self.low + self.high)
    }

    /// Half the range: actual units per coded unit.
    pub fn half_range(&self) -> f64 {
        0.5 * (self.high - self.low)
    }

    /// Coded value of an actual one: 2(actual − mid)/range.
    pub fn to_coded(&self, actual: f64) -> f64 {
        (actual - self.mid()) / self.half_range()
    }

    /// Actual value of a coded one (coded values beyond ±1, such as CCC axial points, map outside the
    /// range, as in Design-Expert).
    pub fn to_actual(&self, coded: f64) -> f64 {
        self.mid() + coded * self.half_range()
    }
}

fn convert(runs: &[Vec<f64>], factors: &[Factor], f: impl Fn(&Factor, f64) -> f64) -> Result<Vec<Vec<f64>>> {
    super::check_runs(runs, factors.len(), "runs")?;
    Ok(runs
        .iter()
        .map(|r| r.iter().zip(factors).map(|(&v, fac)| f(fac, v)).collect())
        .collect())
}

/// Converts coded runs to actual units.
pub fn to_actual(runs: &[Vec<f64>], factors: &[Factor]) -> Result<Vec<Vec<f64>>> {
    convert(runs, factors, Factor::to_actual)
}

/// Converts actual runs to coded units.
pub fn to_coded(runs: &[Vec<f64>], factors: &[Factor]) -> Result<Vec<Vec<f64>>> {
    convert(runs, factors, Factor::to_coded)
}

/// The most runs a generated design may have (a guard against exhausting memory).
const MAX_RUNS: usize = 1 << 20;

/// The 2^k full factorial in standard order (k = 1 … 20).
pub fn full_factorial(k: usize) -> Result<Design> {
    if !(1..=20).contains(&k) {
        return Err(invalid("k", format!("{k}: expected 1 to 20 factors")));
    }
    Ok(Design {
        kind: DesignKind::FullFactorial,
        factors: k,
        runs: two_level_runs(k),
        point_types: vec![PointType::Factorial; 1 << k],
        alpha: None,
        fraction: None,
    })
}

/// The runs of a 2^k factorial in standard order.
fn two_level_runs(k: usize) -> Vec<Vec<f64>> {
    (0..1usize << k)
        .map(|r| (0..k).map(|j| if r >> j & 1 == 1 { 1.0 } else { -1.0 }).collect())
        .collect()
}

/// The general full factorial with `levels[j]` ≥ 2 equally spaced coded levels in [−1, 1] for factor
/// j, first factor fastest (as pyDOE3 `fullfact`, scaled to coded units).
pub fn general_factorial(levels: &[usize]) -> Result<Design> {
    if levels.is_empty() || levels.len() > MAX_FACTORS {
        return Err(invalid(
            "levels",
            format!("{} factors: expected 1 to {MAX_FACTORS}", levels.len()),
        ));
    }
    let mut n = 1usize;
    for (j, &l) in levels.iter().enumerate() {
        if l < 2 {
            return Err(invalid(
                format!("levels[{j}]"),
                format!("{l}: expected at least 2 levels"),
            ));
        }
        n = n.saturating_mul(l);
    }
    if n > MAX_RUNS {
        return Err(invalid("levels", format!("{n} runs: at most {MAX_RUNS}")));
    }
    let runs = (0..n)
        .map(|r| {
            let mut rest = r;
            levels
                .iter()
                .map(|&l| {
                    let i = rest % l;
                    rest /= l;
                    -1.0 + 2.0 * i as f64 / (l - 1) as f64
                })
                .collect()
        })
        .collect();
    Ok(Design {
        kind: DesignKind::GeneralFactorial,
        factors: levels.len(),
        runs,
        point_types: vec![PointType::Factorial; n],
        alpha: None,
        fraction: None,
    })
}

/// One parsed generator: the generated factor, the base factors' mask, the sign.
struct Generator {
    factor: usize,
    base: u32,
    sign: i8,
}

fn parse_generator(text: &str, k: usize, base_k: usize, field: &str) -> Result<Generator> {
    let bad = |m: String| invalid(field, format!("{text:?}: {m}"));
    let (lhs, rhs) = text
        .split_once('=')
        .ok_or_else(|| bad("expected the form \"D = ABC\"".into()))?;
    let lhs = lhs.trim();
    let mut lc = lhs.chars();
    let factor = match (lc.next(), lc.next()) {
        (Some(c), None) => letter_index(c).ok_or_else(|| bad(format!("{c:?} is not a factor letter")))?,
        _ => return Err(bad("the left side must be one factor letter".into())),
    };
    if factor < base_k || factor >= k {
        return Err(bad(format!(
            "the generated factor must be one of the last {} letters ({} … {})",
            k - base_k,
            factor_letter(base_k),
            factor_letter(k - 1)
        )));
    }
    let rhs = rhs.trim();
    let (sign, word) = match rhs.strip_prefix('-') {
        Some(w) => (-1, w),
        None => (1, rhs.strip_prefix('+').unwrap_or(rhs)),
    };
    let mut base = 0u32;
    for c in word.chars().filter(|c| !c.is_whitespace() && *c != '*') {
        let i = letter_index(c).ok_or_else(|| bad(format!("{c:?} is not a factor letter")))?;
        if i >= base_k {
            return Err(bad(format!(
                "{c} is not a base factor (the base factors are A … {})",
                factor_letter(base_k - 1)
            )));
        }
        if base & (1 << i) != 0 {
            return Err(bad(format!("{c} appears twice")));
        }
        base |= 1 << i;
    }
    if base == 0 {
        return Err(bad("the right side names no base factor".into()));
    }
    Ok(Generator { factor, base, sign })
}

/// The two-level fractional factorial 2^(k−p) with the `p = generators.len()` generators, e.g.
/// `fractional_factorial(5, &["E = ABCD"])`. The base factors are the first k − p letters, in standard
/// order; each generator defines one of the last p factors as a signed product of base factors.
pub fn fractional_factorial(k: usize, generators: &[&str]) -> Result<Design> {
    let (runs, fraction) = fractional_runs(k, generators)?;
    let n = runs.len();
    Ok(Design {
        kind: if generators.is_empty() {
            DesignKind::FullFactorial
        } else {
            DesignKind::FractionalFactorial
        },
        factors: k,
        runs,
        point_types: vec![PointType::Factorial; n],
        alpha: None,
        fraction,
    })
}

fn fractional_runs(k: usize, generators: &[&str]) -> Result<(Vec<Vec<f64>>, Option<Fraction>)> {
    let p = generators.len();
    if !(1..=MAX_FACTORS).contains(&k) || p >= k || k - p > 20 {
        return Err(invalid(
            "k",
            format!("{k} factors with {p} generators: expected 1 ≤ k ≤ {MAX_FACTORS}, p < k, k − p ≤ 20"),
        ));
    }
    let base_k = k - p;
    let mut gens: Vec<Generator> = Vec::with_capacity(p);
    for (g, text) in generators.iter().enumerate() {
        let gen = parse_generator(text, k, base_k, &format!("generators[{g}]"))?;
        if gens.iter().any(|o| o.factor == gen.factor) {
            return Err(invalid(
                format!("generators[{g}]"),
                format!("{text:?}: factor {} is generated twice", factor_letter(gen.factor)),
            ));
        }
        gens.push(gen);
    }
    let mut runs = two_level_runs(base_k);
    for r in &mut runs {
        r.resize(k, 0.0);
        for g in &gens {
            let prod: f64 = (0..base_k).filter(|i| g.base & (1 << i) != 0).map(|i| r[i]).product();
            r[g.factor] = f64::from(g.sign) * prod;
        }
    }
    if p == 0 {
        return Ok((runs, None));
    }
    // The defining relation is the group generated by the words I = ±(base letters)(generated letter).
    let basis: Vec<(u32, i8)> = gens.iter().map(|g| (g.base | 1 << g.factor, g.sign)).collect();
    let mut words: Vec<(u32, i8)> = (1..1u32 << p)
        .map(|sel| {
            basis
                .iter()
                .enumerate()
                .filter(|(i, _)| sel & (1 << i) != 0)
                .fold((0u32, 1i8), |(w, s), (_, &(bw, bs))| (w ^ bw, s * bs))
        })
        .collect();
    words.sort_by_key(|&(w, _)| (w.count_ones(), std::cmp::Reverse(w.reverse_bits())));
    let resolution = words.iter().map(|&(w, _)| w.count_ones()).min().unwrap_or(0);
    let fraction = Fraction {
        generators: gens
            .iter()
            .map(|g| format!("{} = {}", factor_letter(g.factor), word_name(g.base, g.sign)))
            .collect(),
        defining_relation: words.iter().map(|&(w, s)| word_name(w, s)).collect(),
        resolution,
        words,
    };
    Ok((runs, Some(fraction)))
}

/// Where the axial points of a central composite design lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum CcdFace {
    /// CCC: axial points at ±α outside the factorial cube (5 levels).
    Circumscribed,
    /// CCI: the CCC scaled so the axial points are at ±1 and the factorial ones at ±1/α.
    Inscribed,
    /// CCF: axial points on the faces of the cube, α = 1 (3 levels, not rotatable).
    FaceCentred,
}

/// The axial distance of a central composite design.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Alpha {
    /// α = n_f^(1/4), n_f the number of factorial points (2^(k−p)).
    Rotatable,
    /// pyDOE3's orthogonal α = sqrt(k (1 + n_a0/n_a) / (1 + n_f0/n_f)), n_a = 2k axial points,
    /// n_f0 and n_a0 the centre points of the factorial and axial parts.
    Orthogonal,
    /// A given α > 0.
    Value(f64),
}

/// Options of [`central_composite`]. The default is pyDOE3's `ccdesign`: circumscribed, orthogonal α,
/// 4 + 4 centre points, full factorial core.
#[derive(Debug, Clone, PartialEq)]
pub struct CcdOptions {
    /// Where the axial points lie.
    pub face: CcdFace,
    /// The axial distance (ignored for face-centred designs, where it is 1).
    pub alpha: Alpha,
    /// Centre points (with the factorial part, with the axial part), as pyDOE3's `center=(a, b)`.
    pub centre: (usize, usize),
    /// Generators of a fractional factorial core (empty: full factorial), as [`fractional_factorial`].
    pub generators: Vec<String>,
}

impl Default for CcdOptions {
    fn default() -> Self {
        CcdOptions {
            face: CcdFace::Circumscribed,
            alpha: Alpha::Orthogonal,
            centre: (4, 4),
            generators: Vec::new(),
        }
    }
}

/// The axial distance α for `k` factors on a core of `factorial_points` with the given options.
pub fn ccd_alpha(k: usize, factorial_points: usize, options: &CcdOptions) -> Result<f64> {
    if options.face == CcdFace::FaceCentred {
        return match options.alpha {
            Alpha::Value(a) if a != 1.0 => Err(invalid(
                "alpha",
                format!("{a}: a face-centred design has α = 1; use Circumscribed or Inscribed"),
            )),
            _ => Ok(1.0),
        };
    }
    let nf = factorial_points as f64;
    Ok(match options.alpha {
        Alpha::Rotatable => nf.powf(0.25),
        Alpha::Orthogonal => {
            let na = 2.0 * k as f64;
            let (nf0, na0) = (options.centre.0 as f64, options.centre.1 as f64);
            (k as f64 * (1.0 + na0 / na) / (1.0 + nf0 / nf)).sqrt()
        }
        Alpha::Value(a) => {
            if !(a.is_finite() && a > 0.0) {
                return Err(invalid("alpha", format!("{a}: expected a finite α > 0")));
            }
            a
        }
    })
}

/// The central composite design for `k` ≥ 2 factors: factorial (or fractional) core, its centre
/// points, 2k axial points, their centre points (pyDOE3's order).
pub fn central_composite(k: usize, options: &CcdOptions) -> Result<Design> {
    if k < 2 {
        return Err(invalid(
            "k",
            format!("{k}: a central composite design needs at least 2 factors"),
        ));
    }
    if options.centre.0 > MAX_RUNS || options.centre.1 > MAX_RUNS {
        return Err(invalid(
            "centre",
            format!("{:?}: at most {MAX_RUNS} centre points in each part", options.centre),
        ));
    }
    let gens: Vec<&str> = options.generators.iter().map(String::as_str).collect();
    let (mut core, fraction) = fractional_runs(k, &gens)?;
    let alpha = ccd_alpha(k, core.len(), options)?;
    let (fact_scale, axial) = match options.face {
        CcdFace::Inscribed => (1.0 / alpha, 1.0),
        CcdFace::Circumscribed => (1.0, alpha),
        CcdFace::FaceCentred => (1.0, 1.0),
    };
    let mut types = vec![PointType::Factorial; core.len()];
    for r in &mut core {
        r.iter_mut().for_each(|v| *v *= fact_scale);
    }
    let mut runs = core;
    let centre = |runs: &mut Vec<Vec<f64>>, types: &mut Vec<PointType>, n: usize| {
        for _ in 0..n {
            runs.push(vec![0.0; k]);
            types.push(PointType::Centre);
        }
    };
    centre(&mut runs, &mut types, options.centre.0);
    for j in 0..k {
        for s in [-1.0, 1.0] {
            let mut r = vec![0.0; k];
            r[j] = s * axial;
            runs.push(r);
            types.push(PointType::Axial);
        }
    }
    centre(&mut runs, &mut types, options.centre.1);
    Ok(Design {
        kind: DesignKind::CentralComposite { face: options.face },
        factors: k,
        runs,
        point_types: types,
        alpha: Some(alpha),
        fraction,
    })
}

/// The published Plackett–Burman generator row for 12 runs (Plackett & Burman 1946).
pub const PB12_GENERATOR: &str = "++-+++---+-";
/// The published Plackett–Burman generator row for 20 runs.
pub const PB20_GENERATOR: &str = "++--++++-+-+----++-";

/// The Plackett–Burman design of `runs` = 12 or 20 runs for `k` ≤ runs − 1 factors: the published
/// generator row, each next row its cyclic shift one place to the right, a last row of all −; factors
/// take the first k columns.
pub fn plackett_burman(runs: usize, k: usize) -> Result<Design> {
    let gen = match runs {
        12 => PB12_GENERATOR,
        20 => PB20_GENERATOR,
        _ => {
            return Err(invalid(
                "runs",
                format!("{runs}: Plackett–Burman designs of 12 or 20 runs"),
            ))
        }
    };
    if !(1..runs).contains(&k) {
        return Err(invalid(
            "k",
            format!("{k}: a {runs}-run design takes 1 to {} factors", runs - 1),
        ));
    }
    let mut row: Vec<f64> = gen.chars().map(|c| if c == '+' { 1.0 } else { -1.0 }).collect();
    let mut rows = Vec::with_capacity(runs);
    for _ in 0..runs - 1 {
        rows.push(row[..k].to_vec());
        row.rotate_right(1);
    }
    rows.push(vec![-1.0; k]);
    Ok(Design {
        kind: DesignKind::PlackettBurman,
        factors: k,
        runs: rows,
        point_types: vec![PointType::Factorial; runs],
        alpha: None,
        fraction: None,
    })
}

/// The blocks of the classical Box–Behnken designs (1-based factor numbers): all pairs for k = 3, 4,
/// 5; the partially balanced incomplete blocks of Box & Behnken (1960) for k = 6 and 7.
fn bbd_blocks(k: usize) -> Vec<Vec<usize>> {
    match k {
        6 => vec![
            vec![1, 2, 4],
            vec![2, 3, 5],
            vec![3, 4, 6],
            vec![1, 4, 5],
            vec![2, 5, 6],
            vec![1, 3, 6],
        ],
        7 => vec![
            vec![4, 5, 6],
            vec![1, 6, 7],
            vec![2, 5, 7],
            vec![1, 2, 4],
            vec![3, 4, 7],
            vec![1, 3, 5],
            vec![2, 3, 6],
        ],
        _ => (1..=k).flat_map(|i| (i + 1..=k).map(move |j| vec![i, j])).collect(),
    }
}

/// The classical Box–Behnken design for 3 ≤ k ≤ 7 factors with `centre` centre points: 12, 24, 40,
/// 48, 56 edge runs for k = 3 … 7.
pub fn box_behnken(k: usize, centre: usize) -> Result<Design> {
    if !(3..=7).contains(&k) {
        return Err(invalid(
            "k",
            format!("{k}: classical Box–Behnken designs exist for 3 to 7 factors"),
        ));
    }
    if centre > MAX_RUNS {
        return Err(invalid("centre", format!("{centre}: at most {MAX_RUNS} centre points")));
    }
    let mut runs = Vec::new();
    for block in bbd_blocks(k) {
        for corner in two_level_runs(block.len()) {
            let mut r = vec![0.0; k];
            for (&f, v) in block.iter().zip(corner) {
                r[f - 1] = v;
            }
            runs.push(r);
        }
    }
    let edges = runs.len();
    runs.extend(std::iter::repeat_n(vec![0.0; k], centre));
    let mut point_types = vec![PointType::Edge; edges];
    point_types.extend(std::iter::repeat_n(PointType::Centre, centre));
    Ok(Design {
        kind: DesignKind::BoxBehnken,
        factors: k,
        runs,
        point_types,
        alpha: None,
        fraction: None,
    })
}
