#include "ptu_conversation.hpp"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <sstream>

namespace r2d::interop::ptu {

std::string_view transport_name(Transport t) { return t == Transport::tcp ? "tcp" : "pty"; }

namespace {

// One token of a line: a quoted string (unescaped in `text`, as written in `raw`) or a bare word.
struct Token {
    std::string text;
    std::string raw;
    bool quoted = false;
};

// A line split into its conditions, tokens and source.
struct SplitLine {
    std::vector<std::string> conditions;
    std::vector<Token> tokens;
    std::string source;
    bool has_source = false;
};

[[noreturn]] void fail_at(const std::string& name, int line, const std::string& what) {
    throw ConversationError(name + ":" + std::to_string(line) + ": " + what);
}

std::string trim(std::string_view s) {
    const auto first = s.find_first_not_of(" \t\r");
    if (first == std::string_view::npos) return {};
    const auto last = s.find_last_not_of(" \t\r");
    return std::string(s.substr(first, last - first + 1));
}

int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

// Unescapes the inside of a quoted string: \r \n \t \0 \\ \" \xHH.
std::string unescape(std::string_view raw, const std::function<void(const std::string&)>& fail) {
    std::string out;
    for (std::size_t i = 0; i < raw.size(); ++i) {
        if (raw[i] != '\\') {
            out.push_back(raw[i]);
            continue;
        }
        if (++i == raw.size()) fail("a string ends with a lone backslash");
        switch (raw[i]) {
            case 'r': out.push_back('\r'); break;
            case 'n': out.push_back('\n'); break;
            case 't': out.push_back('\t'); break;
            case '0': out.push_back('\0'); break;
            case '\\': out.push_back('\\'); break;
            case '"': out.push_back('"'); break;
            case 'x': {
                const int hi = i + 1 < raw.size() ? hex_value(raw[i + 1]) : -1;
                const int lo = i + 2 < raw.size() ? hex_value(raw[i + 2]) : -1;
                if (hi < 0 || lo < 0) fail("\\x needs two hex digits");
                out.push_back(static_cast<char>(hi * 16 + lo));
                i += 2;
                break;
            }
            default: fail(std::string("unknown escape \\") + raw[i]);
        }
    }
    return out;
}

SplitLine split_line(std::string_view line, const std::function<void(const std::string&)>& fail) {
    SplitLine out;
    std::size_t i = line.find_first_not_of(" \t");
    if (i != std::string_view::npos && line[i] == '[') {
        const auto close = line.find(']', i);
        if (close == std::string_view::npos) fail("a '[' condition list is not closed");
        std::stringstream list(std::string(line.substr(i + 1, close - i - 1)));
        for (std::string c; std::getline(list, c, ',');) {
            c = trim(c);
            if (c.empty()) fail("an empty condition in [...]");
            out.conditions.push_back(c);
        }
        i = close + 1;
    }
    while (i < line.size()) {
        if (line[i] == ' ' || line[i] == '\t' || line[i] == '\r') {
            ++i;
            continue;
        }
        if (line[i] == '"') {
            std::size_t j = i + 1;
            while (j < line.size() && line[j] != '"') j += line[j] == '\\' ? 2 : 1;
            if (j >= line.size()) fail("a quoted string is not closed");
            const std::string raw(line.substr(i + 1, j - i - 1));
            out.tokens.push_back({unescape(raw, fail), raw, true});
            i = j + 1;
            continue;
        }
        std::size_t j = i;
        while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
        const std::string word(line.substr(i, j - i));
        if (word == "--") {
            out.source = trim(line.substr(j));
            out.has_source = true;
            break;
        }
        out.tokens.push_back({word, word, false});
        i = j;
    }
    return out;
}

// The line again, without its source: for messages and for `config` values.
std::string render(const std::vector<std::string>& conditions, const std::vector<Token>& tokens, std::size_t from = 0) {
    std::string out;
    if (!conditions.empty()) {
        out += "[";
        for (std::size_t i = 0; i < conditions.size(); ++i) out += (i ? "," : "") + conditions[i];
        out += "] ";
    }
    for (std::size_t i = from; i < tokens.size(); ++i) {
        if (i > from) out += ' ';
        out += tokens[i].quoted ? "\"" + tokens[i].raw + "\"" : tokens[i].raw;
    }
    return out;
}

const std::regex kDuration(R"(^([0-9]+(\.[0-9]+)?)(ms|s)$)");
const std::regex kCount(R"(^([0-9]+|\$\{[^}]+\})$)");
const std::regex kNumberOrVar(R"(^(-?[0-9]+(\.[0-9]+)?|\$\{[^}]+\})$)");
const std::regex kRange(R"(^([\[(])([^,]+),([^\])]+)([\])])$)");
const std::regex kName(R"(^[A-Za-z_][A-Za-z0-9_]*$)");

// The operands of one step, read left to right; every error names the step.
class Args {
public:
    Args(const std::vector<Token>& tokens, std::function<void(const std::string&)> fail)
        : tokens_(tokens), fail_(std::move(fail)) {}

    bool empty() const { return next_ >= tokens_.size(); }
    std::string str(const char* what) {
        if (empty() || !tokens_[next_].quoted) fail_(std::string("expected a quoted ") + what);
        return tokens_[next_++].text;
    }
    std::string word(const char* what) {
        if (empty() || tokens_[next_].quoted) fail_(std::string("expected ") + what);
        return tokens_[next_++].text;
    }
    bool accept(std::string_view keyword) {
        if (empty() || tokens_[next_].quoted || tokens_[next_].text != keyword) return false;
        ++next_;
        return true;
    }
    std::chrono::milliseconds duration(const char* what) {
        const std::string w = word(what);
        std::smatch m;
        if (!std::regex_match(w, m, kDuration)) fail_(std::string(what) + ": expected a duration like 600ms or 2s, got '" + w + "'");
        const double v = std::stod(m[1].str()) * (m[3].str() == "s" ? 1000.0 : 1.0);
        return std::chrono::milliseconds(static_cast<long long>(v + 0.5));
    }
    std::string count(const char* what) {
        const std::string w = word(what);
        if (!std::regex_match(w, kCount)) fail_(std::string(what) + ": expected a count or ${var}, got '" + w + "'");
        return w;
    }
    std::size_t number(const char* what) {
        const std::string w = word(what);
        if (w.empty() || !std::all_of(w.begin(), w.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }))
            fail_(std::string(what) + ": expected a whole number, got '" + w + "'");
        return static_cast<std::size_t>(std::stoul(w));
    }
    Wait wait(bool allow_unlimited) {
        Wait w;
        if (accept("idle")) {
            w.kind = Wait::Kind::idle;
        } else if (!accept("timeout")) {
            fail_("expected 'timeout DURATION' or 'idle DURATION'");
        }
        if (w.kind == Wait::Kind::total && allow_unlimited && accept("none")) {
            w.kind = Wait::Kind::unlimited;
            return w;
        }
        w.limit = duration("the wait");
        return w;
    }
    void done() {
        if (!empty()) fail_("unexpected '" + tokens_[next_].text + "'");
    }
    [[noreturn]] void fail(const std::string& what) {
        fail_(what);
        throw ConversationError(what);  // not reached: fail_ throws
    }

private:
    const std::vector<Token>& tokens_;
    std::size_t next_ = 0;
    std::function<void(const std::string&)> fail_;
};

const std::map<std::string, ValueRule>& value_rules() {
    static const std::map<std::string, ValueRule> rules{
        {"py_float", ValueRule::py_float},
        {"py_int", ValueRule::py_int},
        {"py_split_float", ValueRule::py_split_float},
        {"py_split_int", ValueRule::py_split_int},
        {"py_split_word", ValueRule::py_split_word},
        {"digit_span_long", ValueRule::digit_span_long},
        {"digit_span_double", ValueRule::digit_span_double},
        {"stod_after_first", ValueRule::stod_after_first},
        {"stoi_after_first", ValueRule::stoi_after_first},
        {"cast_double_after_first", ValueRule::cast_double_after_first},
        {"cast_int_after_first", ValueRule::cast_int_after_first},
    };
    return rules;
}

bool rule_takes_argument(ValueRule r) {
    return r == ValueRule::py_float || r == ValueRule::py_int || r == ValueRule::py_split_float ||
           r == ValueRule::py_split_int || r == ValueRule::py_split_word;
}

Compare parse_compare(Args& a) {
    static const std::map<std::string, Compare::Op> ops{{"==", Compare::Op::eq}, {"!=", Compare::Op::ne},
                                                        {">", Compare::Op::gt},  {">=", Compare::Op::ge},
                                                        {"<", Compare::Op::lt},  {"<=", Compare::Op::le}};
    Compare c;
    if (a.accept("in")) {
        const std::string range = a.word("a range like [0,300) after 'in'");
        std::smatch m;
        if (!std::regex_match(range, m, kRange)) a.fail("expected a range like [0,300) or (-350,0], got '" + range + "'");
        c.op = Compare::Op::in_range;
        c.lower_closed = m[1].str() == "[";
        c.a = trim(m[2].str());
        c.b = trim(m[3].str());
        c.upper_closed = m[4].str() == "]";
        if (!std::regex_match(c.a, kNumberOrVar) || !std::regex_match(c.b, kNumberOrVar))
            a.fail("range bounds must be numbers or ${var}, got '" + range + "'");
        return c;
    }
    for (const auto& [text, op] : ops) {
        if (!a.accept(text)) continue;
        c.op = op;
        c.a = a.word("a number or ${var} after the comparison");
        if (!std::regex_match(c.a, kNumberOrVar)) a.fail("expected a number or ${var}, got '" + c.a + "'");
        return c;
    }
    return c;
}

void parse_value(Step& s, Args& a) {
    const std::string rule = a.word("a value rule");
    const auto it = value_rules().find(rule);
    if (it == value_rules().end()) a.fail("unknown value rule '" + rule + "'");
    s.rule = it->second;
    if (rule_takes_argument(s.rule)) s.rule_arg = a.number("the rule's offset or index");
    s.compare = parse_compare(a);
    if (a.accept("save")) {
        s.save_as = a.word("a variable name after 'save'");
        if (!std::regex_match(s.save_as, kName)) a.fail("bad variable name '" + s.save_as + "'");
    }
    a.done();
}

void parse_read(Step& s, Args& a) {
    switch (s.op) {
        case Op::read_line:
            s.strings.push_back(a.str("end of line"));
            if (a.accept("max")) s.max_bytes = a.number("max");
            s.wait = a.wait(true);
            break;
        case Op::read_n:
            s.count = a.count("the byte count");
            s.wait = a.wait(false);
            break;
        case Op::read_once:
            s.count = a.count("the byte count");
            s.wait = a.wait(false);
            break;
        case Op::read_framed:
            s.strings.push_back(a.str("first bytes"));
            s.strings.push_back(a.str("last bytes"));
            s.wait = a.wait(false);
            if (s.wait.kind != Wait::Kind::total) a.fail("read_framed needs 'timeout DURATION'");
            break;
        default:  // skip_lines_until
            s.strings.push_back(a.str("text that ends the skipping"));
            if (!a.accept("lines")) a.fail("expected 'lines N'");
            s.max_lines = a.number("lines");
            if (a.accept("max")) s.max_bytes = a.number("max");
            s.wait = a.wait(false);
            break;
    }
    a.done();
}

void parse_operands(Step& s, Args& a) {
    switch (s.op) {
        case Op::connect: case Op::close: case Op::flush: case Op::expect_nothing_waiting: case Op::drop_sent:
            break;
        case Op::sleep: s.duration = a.duration("sleep"); break;
        case Op::send: case Op::cut_from: case Op::erase_first: case Op::strip_trailing: case Op::expect_eq:
        case Op::expect_prefix: case Op::expect_not_prefix: case Op::expect_contains: case Op::expect_not_contains:
            s.strings.push_back(a.str("string"));
            break;
        case Op::expect_one_of: case Op::remove_all:
            do s.strings.push_back(a.str("string")); while (!a.empty());
            break;
        case Op::drop_tail: case Op::expect_min_len: s.count = a.count("the byte count"); break;
        case Op::read_line: case Op::read_n: case Op::read_once: case Op::read_framed: case Op::skip_lines_until:
            parse_read(s, a);
            return;
        case Op::value: parse_value(s, a); return;
        case Op::flag:
            s.flag_name = a.word("a flag name");
            if (!std::regex_match(s.flag_name, kName)) a.fail("bad flag name '" + s.flag_name + "'");
            if (!a.accept("reply_eq")) a.fail("expected 'reply_eq \"...\"'");
            s.strings.push_back(a.str("string"));
            break;
    }
    a.done();
}

const std::map<std::string, Op>& op_names() {
    static const std::map<std::string, Op> ops{
        {"connect", Op::connect}, {"close", Op::close}, {"flush", Op::flush}, {"sleep", Op::sleep},
        {"send", Op::send}, {"expect_nothing_waiting", Op::expect_nothing_waiting},
        {"read_line", Op::read_line}, {"read_n", Op::read_n}, {"read_once", Op::read_once},
        {"read_framed", Op::read_framed}, {"skip_lines_until", Op::skip_lines_until},
        {"cut_from", Op::cut_from}, {"drop_sent", Op::drop_sent}, {"drop_tail", Op::drop_tail},
        {"erase_first", Op::erase_first}, {"strip_trailing", Op::strip_trailing}, {"remove_all", Op::remove_all},
        {"expect_eq", Op::expect_eq}, {"expect_one_of", Op::expect_one_of}, {"expect_prefix", Op::expect_prefix},
        {"expect_not_prefix", Op::expect_not_prefix}, {"expect_contains", Op::expect_contains},
        {"expect_not_contains", Op::expect_not_contains}, {"expect_min_len", Op::expect_min_len},
        {"value", Op::value}, {"flag", Op::flag},
    };
    return ops;
}

// A `define NAME PARAM...` block: its parameters and its body lines (number, text).
struct Macro {
    std::vector<std::string> params;
    std::vector<std::pair<int, std::string>> body;
};

// Replaces $PARAM in a body line by the call's argument as written (longest names first).
std::string substitute(std::string line, const Macro& m, const std::vector<Token>& args) {
    std::vector<std::size_t> order(m.params.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return m.params[a].size() > m.params[b].size(); });
    for (const std::size_t i : order) {
        const std::string key = "$" + m.params[i];
        for (std::size_t at = line.find(key); at != std::string::npos; at = line.find(key, at)) {
            line.replace(at, key.size(), args[i].raw);
            at += args[i].raw.size();
        }
    }
    return line;
}

class Parser {
public:
    explicit Parser(std::string name) : name_(std::move(name)) {}

    Conversation run(std::string_view text) {
        std::vector<std::string> lines;
        std::stringstream in{std::string(text)};
        for (std::string l; std::getline(in, l);) lines.push_back(l);
        conv_.name = name_;
        for (std::size_t i = 0; i < lines.size(); ++i) {
            const int number = static_cast<int>(i) + 1;
            const std::string t = trim(lines[i]);
            if (t.empty() || t[0] == '#') continue;
            if (t.rfind("define ", 0) == 0) {
                i = read_macro(lines, i);
                continue;
            }
            line(t, number, 0, {}, "", "", 0);
        }
        if (conv_.client.empty()) fail_at(name_, 1, "no 'client' line");
        if (conv_.transports.empty()) fail_at(name_, 1, "no 'transports' line");
        if (conv_.steps.empty()) fail_at(name_, 1, "no steps");
        return conv_;
    }

private:
    std::size_t read_macro(const std::vector<std::string>& lines, std::size_t at) {
        const int number = static_cast<int>(at) + 1;
        const auto fail = [&](const std::string& w) { fail_at(name_, number, w); };
        const SplitLine head = split_line(lines[at], fail);
        if (head.tokens.size() < 2) fail("define needs a name");
        const std::string name = head.tokens[1].text;
        if (!std::regex_match(name, kName) || op_names().count(name) != 0 || macros_.count(name) != 0)
            fail("bad or repeated macro name '" + name + "'");
        Macro m;
        for (std::size_t k = 2; k < head.tokens.size(); ++k) {
            if (!std::regex_match(head.tokens[k].text, kName)) fail("bad parameter name '" + head.tokens[k].text + "'");
            m.params.push_back(head.tokens[k].text);
        }
        for (std::size_t i = at + 1; i < lines.size(); ++i) {
            const std::string t = trim(lines[i]);
            if (t == "end") {
                if (m.body.empty()) fail("macro '" + name + "' has no steps");
                macros_[name] = m;
                return i;
            }
            if (!t.empty() && t[0] != '#') m.body.emplace_back(static_cast<int>(i) + 1, t);
        }
        fail_at(name_, number, "macro '" + name + "' has no 'end'");
    }

    // One line: a header directive, a macro call or a step. Inside a macro, `call_*` describe the call.
    void line(const std::string& text, int number, int body_line, const std::vector<std::string>& call_conditions,
              const std::string& call_text, const std::string& call_source, int depth) {
        const int where = body_line != 0 ? body_line : number;
        const auto fail = [&](const std::string& w) {
            fail_at(name_, where, (call_text.empty() ? "" : "in '" + call_text + "': ") + w);
        };
        SplitLine sl = split_line(text, fail);
        if (sl.tokens.empty()) fail("no step");
        const Token& head = sl.tokens.front();
        if (head.quoted) fail("a line must start with a step name");
        if (depth == 0 && header(head.text, sl, text, fail)) return;
        if (!sl.has_source) fail("'" + head.text + "' has no '-- source'");
        std::vector<std::string> conditions = call_conditions;
        conditions.insert(conditions.end(), sl.conditions.begin(), sl.conditions.end());
        const std::string own = render(sl.conditions, sl.tokens);
        const std::string shown = call_text.empty() ? own : call_text + " > " + own;
        const std::string source = call_source.empty() ? sl.source : call_source + " | " + sl.source;
        if (const auto m = macros_.find(head.text); m != macros_.end()) {
            if (depth > 4) fail("macros nested too deeply");
            const std::vector<Token> args(sl.tokens.begin() + 1, sl.tokens.end());
            if (args.size() != m->second.params.size())
                fail("macro '" + head.text + "' takes " + std::to_string(m->second.params.size()) + " argument(s), got " +
                     std::to_string(args.size()));
            for (const auto& [n, body] : m->second.body)
                line(substitute(body, m->second, args), number, n, conditions, shown, source, depth + 1);
            return;
        }
        const auto op = op_names().find(head.text);
        if (op == op_names().end()) fail("unknown step '" + head.text + "'");
        Step s;
        s.op = op->second;
        s.conditions = conditions;
        s.source = source;
        s.text = shown;
        s.line = number;
        s.body_line = body_line;
        const std::vector<Token> rest(sl.tokens.begin() + 1, sl.tokens.end());
        Args a(rest, [&](const std::string& w) { fail(head.text + ": " + w); });
        parse_operands(s, a);
        conv_.steps.push_back(std::move(s));
    }

    bool header(const std::string& word, const SplitLine& sl, const std::string& text,
                const std::function<void(const std::string&)>& fail) {
        if (word == "client") {
            conv_.client = trim(std::string_view(text).substr(6));
            if (conv_.client.empty()) fail("client needs a description");
            return true;
        }
        if (word == "transports") {
            for (std::size_t i = 1; i < sl.tokens.size(); ++i) {
                const std::string& t = sl.tokens[i].text;
                if (t != "tcp" && t != "pty") fail("transports: expected tcp or pty, got '" + t + "'");
                conv_.transports.push_back(t == "tcp" ? Transport::tcp : Transport::pty);
            }
            if (conv_.transports.empty()) fail("transports: name tcp and/or pty");
            return true;
        }
        if (word == "config" || word == "retry_on_timeout") {
            if (!sl.has_source) fail("'" + word + "' has no '-- source'");
            if (word == "config") {
                const std::string kv = render({}, sl.tokens, 1);
                if (kv.find('=') == std::string::npos) fail("config: expected 'key = value'");
                conv_.config.push_back(kv);
            } else {
                const std::vector<Token> rest(sl.tokens.begin() + 1, sl.tokens.end());
                Args a(rest, [&](const std::string& w) { fail("retry_on_timeout: " + w); });
                if (!a.accept("reconnect")) a.fail("expected 'reconnect DURATION'");
                conv_.retry_reconnect = a.duration("the pause before reconnecting");
                a.done();
            }
            return true;
        }
        return false;
    }

    std::string name_;
    Conversation conv_;
    std::map<std::string, Macro> macros_;
};

}  // namespace

Conversation parse_conversation(std::string_view text, const std::string& name) { return Parser(name).run(text); }

Conversation load_conversation(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw ConversationError(path + ": cannot read the file");
    std::stringstream text;
    text << in.rdbuf();
    const auto slash = path.find_last_of('/');
    return parse_conversation(text.str(), slash == std::string::npos ? path : path.substr(slash + 1));
}

}  // namespace r2d::interop::ptu
