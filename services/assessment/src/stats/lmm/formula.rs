//! Model formulas in lme4's syntax, the part the lab's models use:
//! `y ~ A*B + C + A:C + (1 + A*B | g) + (1 | g:h)`.
//!
//! Fixed part: an intercept (implicit, or an explicit `1`), factor names joined by `+`, `*`
//! (`A*B` is `A + B + A:B`) and `:` (interaction; binds tighter than `*`, as in R). Random
//! terms: `(expr | g)`, where `expr` is written like the fixed part and `g` is a grouping
//! factor or an interaction of factors (`g:h`); the term's intercept is implicit, as in
//! lme4. Not accepted, with a message saying so: removing the intercept (`0 +`, `- 1`),
//! uncorrelated terms (`||`), nested-grouping shorthand (`g/h`), functions and numbers.
//!
//! Terms are ordered as R's `terms()` orders them: by degree (main effects, then two-way
//! interactions, ...), then in the order they first appear; a term's label lists its
//! variables in the order they first appear in the formula (`Arm:Loading`).

use dyad_kit::Error;

/// One model term: the variables it multiplies, as indices into [`Formula::variables`],
/// in formula order. The empty set is the intercept.
pub type Term = Vec<usize>;

/// A random-effects term `(terms | group)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomTerm {
    /// The term's model terms in R's order, the intercept first.
    pub terms: Vec<Term>,
    /// The grouping variables (more than one for `g:h`), indices into `variables`.
    pub group: Vec<usize>,
    /// The term as written, normalized: `1 + Arm * Loading | Subject`.
    pub text: String,
}

/// A parsed formula.
#[derive(Debug, Clone, PartialEq)]
pub struct Formula {
    /// The response column.
    pub response: String,
    /// Every predictor and grouping variable, in order of first appearance.
    pub variables: Vec<String>,
    /// Fixed-effect terms in R's order, without the intercept (which is always in).
    pub fixed: Vec<Term>,
    pub random: Vec<RandomTerm>,
}

impl Formula {
    /// R's label of a term: `Arm`, `Arm:Loading`; `(Intercept)` for the empty term.
    pub fn label(&self, t: &Term) -> String {
        if t.is_empty() {
            return "(Intercept)".into();
        }
        t.iter()
            .map(|&v| self.variables[v].as_str())
            .collect::<Vec<_>>()
            .join(":")
    }

    /// The grouping factor's name as lme4 prints it: `Subject`, `Subject:Resonance`.
    pub fn group_label(&self, r: &RandomTerm) -> String {
        self.label(&r.group)
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Name(String),
    Num(String),
    Op(char),
}

fn bad(formula: &str, why: &str) -> Error {
    Error::invalid("formula", format!("{formula:?}"), why)
}

fn tokenize(s: &str) -> Result<Vec<Tok>, Error> {
    let mut out = Vec::new();
    let mut chars = s.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
        } else if c.is_ascii_alphabetic() || c == '_' || c == '.' {
            let mut name = String::new();
            while let Some(&c) = chars.peek() {
                if c.is_alphanumeric() || c == '_' || c == '.' {
                    name.push(c);
                    chars.next();
                } else {
                    break;
                }
            }
            out.push(Tok::Name(name));
        } else if c == '`' {
            // Backquoted names, as R allows for columns with spaces or symbols.
            chars.next();
            let mut name = String::new();
            loop {
                match chars.next() {
                    Some('`') => break,
                    Some(c) => name.push(c),
                    None => return Err(bad(s, "unterminated backquoted name")),
                }
            }
            if name.is_empty() {
                return Err(bad(s, "empty backquoted name"));
            }
            out.push(Tok::Name(name));
        } else if c.is_ascii_digit() {
            let mut num = String::new();
            while let Some(&c) = chars.peek() {
                if c.is_ascii_digit() || c == '.' {
                    num.push(c);
                    chars.next();
                } else {
                    break;
                }
            }
            out.push(Tok::Num(num));
        } else if "~+*:|()-/^".contains(c) {
            out.push(Tok::Op(c));
            chars.next();
        } else {
            return Err(bad(s, &format!("unexpected character {c:?}")));
        }
    }
    Ok(out)
}

struct Parser<'a> {
    text: &'a str,
    toks: Vec<Tok>,
    pos: usize,
    variables: Vec<String>,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos)
    }

    fn next(&mut self) -> Option<Tok> {
        let t = self.toks.get(self.pos).cloned();
        self.pos += 1;
        t
    }

    fn var(&mut self, name: &str) -> usize {
        match self.variables.iter().position(|v| v == name) {
            Some(i) => i,
            None => {
                self.variables.push(name.to_string());
                self.variables.len() - 1
            }
        }
    }

    fn err(&self, why: &str) -> Error {
        bad(self.text, why)
    }

    /// A sum of products: returns its terms (with `has_one` set for an explicit `1`).
    fn sum(&mut self, has_one: &mut bool) -> Result<Vec<Term>, Error> {
        let mut terms = self.product(has_one)?;
        while let Some(Tok::Op(c)) = self.peek() {
            match c {
                '+' => {
                    self.next();
                    for t in self.product(has_one)? {
                        push_unique(&mut terms, t);
                    }
                }
                '-' => {
                    return Err(self.err(
                        "removing terms or the intercept ('-') is not supported; \
                         Dyad's models always have an intercept",
                    ));
                }
                _ => break,
            }
        }
        Ok(terms)
    }

    /// `a * b * c` of `:`-chains.
    fn product(&mut self, has_one: &mut bool) -> Result<Vec<Term>, Error> {
        let mut acc = self.chain(has_one)?;
        while let Some(Tok::Op('*')) = self.peek() {
            self.next();
            let rhs = self.chain(has_one)?;
            let mut out = acc.clone();
            for t in &rhs {
                push_unique(&mut out, t.clone());
            }
            for a in &acc {
                for b in &rhs {
                    push_unique(&mut out, union(a, b));
                }
            }
            acc = out;
        }
        Ok(acc)
    }

    /// `a:b:c` of atoms.
    fn chain(&mut self, has_one: &mut bool) -> Result<Vec<Term>, Error> {
        let mut acc = self.atom(has_one)?;
        while let Some(Tok::Op(':')) = self.peek() {
            self.next();
            let rhs = self.atom(has_one)?;
            let mut out = Vec::new();
            for a in &acc {
                for b in &rhs {
                    push_unique(&mut out, union(a, b));
                }
            }
            acc = out;
        }
        Ok(acc)
    }

    fn atom(&mut self, has_one: &mut bool) -> Result<Vec<Term>, Error> {
        match self.next() {
            Some(Tok::Name(n)) => {
                let v = self.var(&n);
                if let Some(Tok::Op('(')) = self.peek() {
                    return Err(self.err(&format!(
                        "functions such as {n}(...) are not supported; add the column to the table"
                    )));
                }
                Ok(vec![vec![v]])
            }
            Some(Tok::Num(n)) if n == "1" => {
                *has_one = true;
                Ok(vec![Vec::new()])
            }
            Some(Tok::Num(n)) if n.parse::<f64>() == Ok(0.0) => Err(self.err(
                "removing the intercept ('0 +') is not supported; Dyad's models always have an intercept",
            )),
            Some(Tok::Num(n)) => Err(self.err(&format!("unexpected number {n}"))),
            Some(Tok::Op('(')) => Err(self.err(
                "parentheses in the fixed part are not supported; expand the terms (A*C + B*C)",
            )),
            Some(Tok::Op(c)) => Err(self.err(&format!("unexpected {c:?}"))),
            None => Err(self.err("ends too early")),
        }
    }

    fn random(&mut self) -> Result<RandomTerm, Error> {
        let start = self.pos;
        let mut has_one = false;
        let mut terms = self.sum(&mut has_one)?;
        match self.next() {
            Some(Tok::Op('|')) => {}
            _ => {
                return Err(self.err(
                    "a parenthesized term must be a random effect such as (1 + Arm | Subject)",
                ));
            }
        }
        if let Some(Tok::Op('|')) = self.peek() {
            return Err(
                self.err("uncorrelated random effects ('||') are not supported; use (1 + A | g)")
            );
        }
        let mut group = Vec::new();
        loop {
            match self.next() {
                Some(Tok::Name(n)) => {
                    let v = self.var(&n);
                    if !group.contains(&v) {
                        group.push(v);
                    }
                }
                _ => return Err(self.err("a random term needs a grouping factor after '|'")),
            }
            match self.peek() {
                Some(Tok::Op(':')) => {
                    self.next();
                }
                Some(Tok::Op('/')) => {
                    return Err(self.err(
                        "nested grouping ('g/h') is not supported; write (1 | g) + (1 | g:h)",
                    ));
                }
                _ => break,
            }
        }
        match self.next() {
            Some(Tok::Op(')')) => {}
            _ => return Err(self.err("a random term must end with ')'")),
        }
        let text = render(&self.toks[start..self.pos - 1]);
        if !terms.iter().any(Vec::is_empty) {
            terms.push(Vec::new());
        }
        sort_terms(&mut terms);
        Ok(RandomTerm { terms, group, text })
    }
}

fn render(toks: &[Tok]) -> String {
    let mut s = String::new();
    for t in toks {
        match t {
            Tok::Name(n) | Tok::Num(n) => s.push_str(n),
            Tok::Op(c @ (':' | '(' | ')')) => s.push(*c),
            Tok::Op(c) => {
                s.push(' ');
                s.push(*c);
                s.push(' ');
            }
        }
    }
    s
}

fn union(a: &Term, b: &Term) -> Term {
    let mut t = a.clone();
    for v in b {
        if !t.contains(v) {
            t.push(*v);
        }
    }
    t.sort_unstable();
    t
}

fn push_unique(terms: &mut Vec<Term>, t: Term) {
    let mut t = t;
    t.sort_unstable();
    if !terms.contains(&t) {
        terms.push(t);
    }
}

/// R's order: by degree, then first appearance (a stable sort keeps the latter).
fn sort_terms(terms: &mut [Term]) {
    terms.sort_by_key(Vec::len);
}

/// Parses `response ~ fixed + (random | group) ...`.
pub fn parse(text: &str) -> Result<Formula, Error> {
    let toks = tokenize(text)?;
    let mut p = Parser {
        text,
        toks,
        pos: 0,
        variables: Vec::new(),
    };
    let response = match (p.next(), p.next()) {
        (Some(Tok::Name(r)), Some(Tok::Op('~'))) => r,
        _ => return Err(p.err("must start with a response column and '~', e.g. E ~ Arm")),
    };
    let mut fixed: Vec<Term> = Vec::new();
    let mut random = Vec::new();
    loop {
        if let Some(Tok::Op('(')) = p.peek() {
            p.next();
            random.push(p.random()?);
        } else {
            let mut has_one = false;
            for t in p.product(&mut has_one)? {
                push_unique(&mut fixed, t);
            }
        }
        match p.next() {
            None => break,
            Some(Tok::Op('+')) => {}
            Some(Tok::Op('-')) => {
                return Err(p.err(
                    "removing terms or the intercept ('-') is not supported; \
                     Dyad's models always have an intercept",
                ));
            }
            Some(t) => return Err(p.err(&format!("unexpected {t:?} between terms"))),
        }
    }
    fixed.retain(|t| !t.is_empty());
    sort_terms(&mut fixed);
    if random.is_empty() {
        return Err(
            p.err("a mixed model needs at least one random-effects term such as (1 | Subject)")
        );
    }
    if p.variables.contains(&response) {
        return Err(p.err(&format!(
            "the response {response:?} also appears on the right-hand side"
        )));
    }
    for r in &random {
        for t in &r.terms {
            if t.iter().any(|v| r.group.contains(v)) {
                return Err(p.err(&format!(
                    "the random term ({}) uses its grouping factor as a predictor",
                    r.text
                )));
            }
        }
    }
    Ok(Formula {
        response,
        variables: p.variables,
        fixed,
        random,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(f: &Formula, ts: &[Term]) -> Vec<String> {
        ts.iter().map(|t| f.label(t)).collect()
    }

    #[test]
    fn expands_like_r() {
        let f = parse("E ~ Arm*Loading*Resonance + (1+Arm*Loading|Subject)").unwrap();
        assert_eq!(f.response, "E");
        assert_eq!(
            labels(&f, &f.fixed),
            [
                "Arm",
                "Loading",
                "Resonance",
                "Arm:Loading",
                "Arm:Resonance",
                "Loading:Resonance",
                "Arm:Loading:Resonance"
            ]
        );
        let r = &f.random[0];
        assert_eq!(
            labels(&f, &r.terms),
            ["(Intercept)", "Arm", "Loading", "Arm:Loading"]
        );
        assert_eq!(f.group_label(r), "Subject");
        assert_eq!(r.text, "1 + Arm * Loading | Subject");
    }

    #[test]
    fn colon_binds_tighter_and_labels_follow_first_appearance() {
        let f = parse("y ~ A + B:A + C*B:A + (A | g) + (1 | g:h)").unwrap();
        assert_eq!(
            labels(&f, &f.fixed),
            ["A", "C", "A:B", "A:B:C"],
            "B:A is labelled A:B; C*B:A is C + A:B + A:B:C"
        );
        assert_eq!(labels(&f, &f.random[0].terms), ["(Intercept)", "A"]);
        assert_eq!(f.group_label(&f.random[1]), "g:h");
    }

    #[test]
    fn refuses_what_it_does_not_fit() {
        for (s, why) in [
            ("y ~ A", "at least one random-effects term"),
            ("y ~ 0 + A + (1|g)", "removing the intercept"),
            ("y ~ A - 1 + (1|g)", "removing terms"),
            ("y ~ A + (1||g)", "uncorrelated"),
            ("y ~ A + (1|g/h)", "nested grouping"),
            ("y ~ log(A) + (1|g)", "functions"),
            ("y ~ (A+B)*C + (1|g)", "must be a random effect"),
            ("y ~ y + (1|g)", "also appears"),
            ("y ~ A + (1+g|g)", "grouping factor as a predictor"),
            ("~ A + (1|g)", "must start"),
            ("y ~ A + (1|g", "must end"),
            ("y ~ A + (1|)", "grouping factor after"),
            ("y ~ A $ B", "unexpected character"),
        ] {
            let e = parse(s).unwrap_err().to_string();
            assert!(e.starts_with("formula = "), "{s}: {e}");
            assert!(e.contains(why), "{s}: {e}");
        }
    }
}
