"""C mutation operators on source text (used by `make mutation`, pyhil/tools/mutation.py).

A light tokenizer (comments, string and character literals and preprocessor lines are
skipped, never mutated) and a structural pass that finds function bodies, statement
starts and brace kinds. Only code inside function bodies is mutated: file-scope tables
(CRC table, message maps) are data, not logic.

Operators (each mutant changes one token or one statement):

    ror-boundary  < <-> <=, > <-> >=            (the off-by-one of a comparison)
    ror-negate    < <-> >=, > <-> <=, == <-> !=  (the comparison inverted)
    boundary      n -> n+1, n -> n-1 for an integer constant next to a comparison
    constant      0 -> 1, 1 -> 0, n -> n+1 for other integer constants
    logical       && <-> ||
    arithmetic    binary + <-> -, += <-> -=
    stmt-delete   an expression statement (assignment, call, ++) or a void `return;`
                  replaced by an empty statement
    return        `return e;` -> `return (T)!(e);` in functions returning uint8_t/bool:
                  the value always changes (0 -> 1, anything else -> 0)

Mutants may not compile (-Werror): the runner counts those as invalid.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

# Longest first: the tokenizer takes the first operator that matches.
_PUNCT = sorted(
    [
        ">>=", "<<=", "...", "->", "++", "--", "<<", ">>", "<=", ">=", "==", "!=", "&&", "||", "+=", "-=",
        "*=", "/=", "%=", "&=", "^=", "|=", "##", "+", "-", "*", "/", "%", "<", ">", "=", "!", "~", "&",
        "|", "^", "?", ":", ";", ",", ".", "(", ")", "[", "]", "{", "}", "#",
    ],
    key=len, reverse=True,
)
_PUNCT_RE = "|".join(re.escape(p) for p in _PUNCT)
_TOKEN_RE = re.compile(
    rf"""(?P<ws>[ \t\r\f\v]+)
    |(?P<nl>\n)
    |(?P<lcomment>//[^\n]*)
    |(?P<bcomment>/\*.*?\*/)
    |(?P<str>"(?:\\.|[^"\\\n])*")
    |(?P<chr>'(?:\\.|[^'\\\n])*')
    |(?P<num>\.?[0-9](?:[eEpP][+-]|[0-9A-Za-z_.])*)
    |(?P<id>[A-Za-z_][A-Za-z_0-9]*)
    |(?P<op>{_PUNCT_RE})""",
    re.S | re.X,
)
_DIRECTIVE_RE = re.compile(r"[ \t]*#")
_INT_RE = re.compile(r"^(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)([uUlL]*)$")

KEYWORDS = frozenset((
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
    "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return",
    "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void",
    "volatile", "while", "_Bool", "_Complex", "bool",
))
TYPE_WORDS = frozenset((
    "char", "const", "double", "enum", "extern", "float", "int", "long", "register", "restrict",
    "short", "signed", "static", "struct", "union", "unsigned", "void", "volatile", "_Bool", "bool",
))
RELATIONAL = ("<", "<=", ">", ">=", "==", "!=")
_BOUNDARY_FLIP = {"<": "<=", "<=": "<", ">": ">=", ">=": ">"}
_NEGATE = {"<": ">=", ">=": "<", ">": "<=", "<=": ">", "==": "!=", "!=": "=="}
_CONTROL = frozenset({"if", "while", "for", "switch"})
OPERATORS = ("ror-boundary", "ror-negate", "boundary", "constant", "logical", "arithmetic",
             "stmt-delete", "return", "condition")


class CSyntaxError(ValueError):
    """The mutator could not follow the structure of a C file."""


@dataclass(frozen=True)
class Token:
    kind: str  # id, num, str, chr, op
    text: str
    start: int
    end: int
    line: int


@dataclass(frozen=True)
class Mutant:
    """One change to one file: the text [start, end) replaced by `replacement`."""

    file: str  # as given to find_mutants (a core file name)
    line: int
    col: int
    start: int
    end: int
    operator: str
    original: str
    replacement: str

    @property
    def key(self) -> str:
        return f"{self.file}:{self.line}:{self.col}:{self.operator}:{self.replacement}"

    def apply(self, source: str) -> str:
        if source[self.start:self.end] != self.original:
            raise CSyntaxError(f"{self.file}:{self.line}: source changed under the mutant {self.key}")
        return source[:self.start] + self.replacement + source[self.end:]

    def describe(self, width: int = 60) -> str:
        """`original -> replacement` on one line, long texts shortened."""
        def short(x: str) -> str:
            x = " ".join(x.split())
            return x if len(x) <= width else x[:width - 3] + "..."
        return f"{short(self.original)} -> {short(self.replacement)}"

    def diff(self, source: str) -> tuple[str, str]:
        """The original line(s) and the mutated line(s) (stripped)."""
        a = source.rfind("\n", 0, self.start) + 1
        b = source.find("\n", self.end)
        b = len(source) if b < 0 else b
        orig = source[a:b]
        mut = orig[:self.start - a] + self.replacement + orig[self.end - a:]
        return " ".join(orig.split()), " ".join(mut.split())


def tokenize(source: str) -> list[Token]:
    """C tokens without comments, whitespace, preprocessor lines and their continuations."""
    tokens: list[Token] = []
    pos, line, n = 0, 1, len(source)
    at_line_start = True
    while pos < n:
        if at_line_start:
            m = _DIRECTIVE_RE.match(source, pos)
            if m:  # a preprocessor directive, up to an unescaped newline
                end = pos
                while True:
                    nl = source.find("\n", end)
                    if nl < 0:
                        end = n
                        break
                    # comments may span lines inside a directive
                    seg = source[end:nl]
                    if "/*" in seg and "*/" not in seg[seg.rfind("/*"):]:
                        close = source.find("*/", end + seg.rfind("/*"))
                        if close < 0:
                            raise CSyntaxError(f"line {line}: unterminated comment")
                        end = close + 2
                        continue
                    if seg.endswith("\\"):
                        end = nl + 1
                        continue
                    end = nl
                    break
                line += source.count("\n", pos, end)
                pos = end
                continue
        m = _TOKEN_RE.match(source, pos)
        if not m:
            raise CSyntaxError(f"line {line}: cannot tokenize {source[pos:pos + 20]!r}")
        kind = m.lastgroup or ""
        text = m.group()
        if kind == "nl":
            line += 1
            at_line_start = True
        else:
            if kind not in ("ws", "bcomment", "lcomment"):
                tokens.append(Token(kind, text, pos, m.end(), line))
                at_line_start = False
            elif kind == "bcomment":
                line += text.count("\n")
        pos = m.end()
    return tokens


def _match_brackets(tokens: list[Token]) -> dict[int, int]:
    pairs = {"(": ")", "[": "]", "{": "}"}
    match: dict[int, int] = {}
    stack: list[int] = []
    for i, t in enumerate(tokens):
        if t.kind != "op":
            continue
        if t.text in pairs:
            stack.append(i)
        elif t.text in (")", "]", "}"):
            if not stack or pairs[tokens[stack[-1]].text] != t.text:
                raise CSyntaxError(f"line {t.line}: unbalanced {t.text!r}")
            j = stack.pop()
            match[i], match[j] = j, i
    if stack:
        raise CSyntaxError(f"line {tokens[stack[-1]].line}: unclosed {tokens[stack[-1]].text!r}")
    return match


@dataclass(frozen=True)
class _Function:
    name: str
    ret: str  # the return type text, e.g. "static uint8_t"
    open: int  # token index of the body's '{'
    close: int


def _is_typeish(t: Token) -> bool:
    return t.kind == "id" and (t.text in TYPE_WORDS or t.text.endswith("_t"))


class _Structure:
    """Brace kinds, function bodies and statement starts of a token list."""

    def __init__(self, tokens: list[Token]) -> None:
        self.tokens = tokens
        self.match = _match_brackets(tokens)
        self.functions: list[_Function] = []
        self.brace_kind: dict[int, str] = {}  # '{' index -> func / block / init / other
        self.func_of: list[_Function | None] = [None] * len(tokens)
        self._classify()

    def prev(self, i: int) -> Token | None:
        return self.tokens[i - 1] if i > 0 else None

    def _classify(self) -> None:
        toks = self.tokens
        stack: list[str] = []
        func: _Function | None = None
        boundary = -1  # last top-level ';' or '}'
        for i, t in enumerate(toks):
            if t.kind == "op" and t.text == "{":
                kind = self._brace_kind(i, stack)
                self.brace_kind[i] = kind
                if kind == "func":
                    close_paren = i - 1
                    name_idx = self.match[close_paren] - 1
                    if name_idx < 0 or toks[name_idx].kind != "id":
                        raise CSyntaxError(f"line {t.line}: function body without a name")
                    ret = " ".join(x.text for x in toks[boundary + 1:name_idx])
                    func = _Function(toks[name_idx].text, ret, i, self.match[i])
                    self.functions.append(func)
                stack.append(kind)
            self.func_of[i] = func
            if t.kind == "op" and t.text == "}":
                stack.pop()
                if not stack:
                    func = None
                    boundary = i
            elif t.kind == "op" and t.text == ";" and not stack:
                boundary = i

    def _brace_kind(self, i: int, stack: list[str]) -> str:
        p = self.prev(i)
        if not stack:
            if p is not None and p.text == ")":
                return "func"
            return "init" if p is not None and p.text == "=" else "other"
        if stack[-1] in ("init", "other"):
            return stack[-1]
        if p is None:
            return "block"
        if p.text in ("=", ",", "(", "return"):
            return "init"
        if p.text == ")":
            opener = self.match[i - 1]
            before = self.tokens[opener - 1] if opener > 0 else None
            return "block" if before is not None and before.text in _CONTROL else "init"
        return "block"

    def in_code(self, i: int) -> bool:
        f = self.func_of[i]
        return f is not None and f.open < i < f.close

    def is_cast_close(self, i: int) -> bool:
        """tokens[i] is the ')' of a cast like (int32_t) or (const uint8_t *)."""
        opener = self.match.get(i)
        if opener is None or opener == i - 1:
            return False
        inner = self.tokens[opener + 1:i]
        return all(_is_typeish(t) or t.text == "*" for t in inner) and _is_typeish(inner[0])

    def statement_end(self, i: int) -> int:
        """Index of the ';' that ends the statement starting at token i."""
        j = i
        toks = self.tokens
        while j < len(toks):
            t = toks[j]
            if t.kind == "op" and t.text in ("(", "[", "{"):
                j = self.match[j] + 1
                continue
            if t.kind == "op" and t.text in (";", "}"):
                return j
            j += 1
        return j


def _int_value(text: str) -> tuple[int, str, str] | None:
    """(value, digits form, suffix) of an integer literal, None for a floating one."""
    m = _INT_RE.match(text)
    if not m:
        return None
    digits, suffix = m.group(1), m.group(2)
    if digits[:2] in ("0x", "0X"):
        return int(digits, 16), digits, suffix
    if len(digits) > 1 and digits[0] == "0":
        return int(digits, 8), digits, suffix
    return int(digits), digits, suffix


def _format_int(value: int, like: str, suffix: str) -> str:
    if like[:2] in ("0x", "0X"):
        width = len(like) - 2
        hexdigits = f"{value:0{width}X}" if any(c.isupper() for c in like[2:]) or like[2:].isdigit() \
            else f"{value:0{width}x}"
        return like[:2] + hexdigits + suffix
    if len(like) > 1 and like[0] == "0":
        return f"0{value:o}" + suffix
    return f"{value}{suffix}"


def find_mutants(source: str, file: str, operators: tuple[str, ...] = OPERATORS) -> list[Mutant]:
    """Every mutant of `source` for the given operators, in source order."""
    unknown = set(operators) - set(OPERATORS)
    if unknown:
        raise ValueError(f"unknown mutation operators: {sorted(unknown)} (known: {', '.join(OPERATORS)})")
    toks = tokenize(source)
    st = _Structure(toks)
    line_starts = [0] + [m.end() for m in re.finditer(r"\n", source)]
    out: list[Mutant] = []
    seen: set[tuple[int, int, str]] = set()

    def add(op: str, start: int, end: int, replacement: str, line: int) -> None:
        if op not in operators or (start, end, replacement) in seen:
            return
        original = source[start:end]
        if original == replacement:
            return
        seen.add((start, end, replacement))
        col = start - line_starts[line - 1] + 1
        out.append(Mutant(file, line, col, start, end, op, original, replacement))

    for i, t in enumerate(toks):
        if not st.in_code(i):
            continue
        prev = toks[i - 1]
        nxt = toks[i + 1] if i + 1 < len(toks) else None
        if t.kind == "op":
            if t.text == "(" and (prev.text in ("if", "while") or toks[st.match[i] + 1].text == "?"):
                close = st.match[i]
                if close > i + 1:
                    a, b = toks[i + 1].start, toks[close - 1].end
                    add("condition", a, b, "1", t.line)
                    add("condition", a, b, "0", t.line)
            if t.text in _BOUNDARY_FLIP:
                add("ror-boundary", t.start, t.end, _BOUNDARY_FLIP[t.text], t.line)
            if t.text in _NEGATE:
                add("ror-negate", t.start, t.end, _NEGATE[t.text], t.line)
            if t.text in ("&&", "||"):
                add("logical", t.start, t.end, "||" if t.text == "&&" else "&&", t.line)
            if t.text in ("+=", "-="):
                add("arithmetic", t.start, t.end, "-=" if t.text == "+=" else "+=", t.line)
            if t.text in ("+", "-") and _binary(st, i):
                add("arithmetic", t.start, t.end, "-" if t.text == "+" else "+", t.line)
        elif t.kind == "num":
            parsed = _int_value(t.text)
            if parsed is None or _array_size(st, i):
                continue
            value, like, suffix = parsed
            if prev.text in RELATIONAL or (nxt is not None and nxt.text in RELATIONAL):
                add("boundary", t.start, t.end, _format_int(value + 1, like, suffix), t.line)
                if value > 0:
                    add("boundary", t.start, t.end, _format_int(value - 1, like, suffix), t.line)
            else:
                new = {0: 1, 1: 0}.get(value, value + 1)
                add("constant", t.start, t.end, _format_int(new, like, suffix), t.line)
    _statement_mutants(source, st, add)
    out.sort(key=lambda m: (m.start, OPERATORS.index(m.operator), m.replacement))
    return out


def _binary(st: _Structure, i: int) -> bool:
    """The + or - at token i is a binary operator (not a sign)."""
    p = st.tokens[i - 1]
    if p.kind == "num":
        return True
    if p.kind == "id":
        return p.text not in KEYWORDS
    if p.text == "]":
        return True
    return p.text == ")" and not st.is_cast_close(i - 1)


def _array_size(st: _Structure, i: int) -> bool:
    """The number at token i is the size in an array declarator (`uint8_t buf[8]`)."""
    toks = st.tokens
    if i < 3 or toks[i - 1].text != "[" or toks[i + 1].text != "]":
        return False
    name, before = toks[i - 2], toks[i - 3]
    return name.kind == "id" and (_is_typeish(before) or before.text == "*" or before.kind == "id")


def _statement_mutants(source: str, st: _Structure, add: Callable[[str, int, int, str, int], None]) -> None:
    toks = st.tokens
    for f in st.functions:
        predicate = (re.search(r"\b(uint8_t|bool|_Bool)\b", f.ret) is not None) and "*" not in f.ret
        void = re.search(r"\bvoid\b", f.ret) is not None and "*" not in f.ret
        cast = "bool" if re.search(r"\bbool\b", f.ret) else "_Bool" if "_Bool" in f.ret else "uint8_t"
        i = f.open + 1
        while i < f.close:
            t = toks[i]
            if t.kind == "op" and t.text in ("(", "["):
                i = st.match[i] + 1  # conditions and headers hold no statements
                continue
            if t.kind == "op" and t.text == "{" and st.brace_kind[i] == "init":
                i = st.match[i] + 1
                continue
            if _statement_start(st, i):
                end = st.statement_end(i)
                if end < len(toks) and toks[end].text == ";":
                    p = toks[i - 1]
                    empty = ";" if p.text in (";", "{", "}", ":") else "{ }"
                    if t.text == "return":
                        if void and end == i + 1:
                            add("stmt-delete", t.start, toks[end].end, empty, t.line)
                        elif predicate and end > i + 1 and not (end == i + 2 and toks[i + 1].kind == "num"):
                            a, b = toks[i + 1].start, toks[end - 1].end
                            add("return", a, b, f"({cast})(({source[a:b]}) == 0)", toks[i + 1].line)
                    elif _expression_statement(st, i):
                        add("stmt-delete", t.start, toks[end].end, empty, t.line)
            i += 1


def _statement_start(st: _Structure, i: int) -> bool:
    p = st.tokens[i - 1]
    if p.kind == "op" and p.text in (";", "{", "}"):
        if p.text == "{" and st.brace_kind.get(i - 1) == "init":
            return False
        return not (p.text == "}" and st.brace_kind.get(st.match[i - 1]) == "init")
    if p.text == ":":  # after a case/default label (no ?: at statement level here)
        k = i - 2
        while k > 0 and st.tokens[k].text not in (";", "{", "}", "case", "default", "?"):
            k -= 1
        return st.tokens[k].text in ("case", "default")
    if p.text == "else":
        return True
    if p.text == ")":
        opener = st.match[i - 1]
        return opener > 0 and st.tokens[opener - 1].text in ("if", "while", "for")
    return False


def _expression_statement(st: _Structure, i: int) -> bool:
    toks = st.tokens
    t, n1 = toks[i], toks[i + 1]
    if t.kind == "op":
        return t.text in ("*", "++", "--")
    if t.kind != "id" or t.text in KEYWORDS or _is_typeish(t):
        return False
    if n1.kind == "id":  # `type name`: a declaration
        return False
    if n1.text == "*" and toks[i + 2].kind == "id" and toks[i + 3].text in ("=", ";", "[", ","):
        return False  # `type *name = ...`
    return n1.text in ("=", "(", "->", ".", "[", "++", "--") or n1.text.endswith("=")
