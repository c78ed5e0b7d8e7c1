#pragma once
// Scripted conversations of public PTU-D48E clients (tests/interop/ptu_clients/*.conv): the
// parsed form of the line format described in tests/interop/ptu_clients/README.md. Pure: no I/O
// beyond what the caller reads into a string.

#include <chrono>
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::interop::ptu {

/// The host link a conversation runs on: r2dsim's PTU TCP port or its PTU pty.
enum class Transport { tcp, pty };

/// "tcp" / "pty".
std::string_view transport_name(Transport t);

/// A malformed conversation file; what() is "FILE:LINE: problem".
class ConversationError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

/// How long a read waits: the whole read (`timeout`), each wait for the next bytes (`idle`), or
/// with no limit (`timeout none`: the client blocks; the player gives up after its cap).
struct Wait {
    enum class Kind { total, idle, unlimited };
    Kind kind = Kind::total;
    std::chrono::milliseconds limit{0};
};

/// How a client turns a reply into a number (see README.md, "value rules").
enum class ValueRule {
    py_float,          ///< Python float(reply[FROM:])
    py_int,            ///< Python int(reply[FROM:])
    py_split_float,    ///< Python float(reply.split()[I])
    py_split_int,      ///< Python int(reply.split()[I])
    py_split_word,     ///< reply.split()[I] must exist
    digit_span_long,   ///< PTUFree: first to last digit, a '-' before it kept, lexical_cast<long>
    digit_span_double, ///< the same with lexical_cast<double>
    stod_after_first,  ///< ROS 2: std::stod of the trimmed text after the first byte
    stoi_after_first,  ///< ROS 2: std::stoi of the same
    cast_double_after_first,  ///< ROS noetic: boost::lexical_cast<double> of the same
    cast_int_after_first,     ///< ROS noetic: boost::lexical_cast<int> of the same
};

/// A comparison the client makes on a value; operands may be `${var}` expressions.
struct Compare {
    enum class Op { none, eq, ne, gt, ge, lt, le, in_range };
    Op op = Op::none;
    std::string a;  ///< the operand (the lower bound of a range)
    std::string b;  ///< the upper bound of a range
    bool lower_closed = true;  ///< `[` (true) or `(` (false)
    bool upper_closed = false; ///< `]` (true) or `)` (false)
};

/// What a step does; README.md describes each.
enum class Op {
    connect, close, flush, sleep, send, expect_nothing_waiting,
    read_line, read_n, read_once, read_framed, skip_lines_until,
    cut_from, drop_sent, drop_tail, erase_first, strip_trailing, remove_all,
    expect_eq, expect_one_of, expect_prefix, expect_not_prefix, expect_contains, expect_not_contains,
    expect_min_len, value, flag,
};

/// One step, after macro expansion.
struct Step {
    Op op = Op::connect;
    std::vector<std::string> strings;  ///< string operands, unescaped (may hold `${var}`)
    std::string count;                 ///< N of read_n/read_once/max/drop_tail/min_len (may be `${var}`)
    std::size_t max_bytes = 0;         ///< read_line / skip_lines_until: longest line (0: no limit)
    std::size_t max_lines = 0;         ///< skip_lines_until
    Wait wait;
    std::chrono::milliseconds duration{0};  ///< sleep
    ValueRule rule = ValueRule::py_float;
    std::size_t rule_arg = 0;          ///< FROM or I of the py_* rules
    Compare compare;
    std::string save_as;               ///< value: the variable it is saved in
    std::string flag_name;             ///< flag
    std::vector<std::string> conditions;  ///< all must hold: "tcp", "pty", a flag, or "!flag"
    std::string source;                ///< the text after "--": where the fact comes from
    std::string text;                  ///< the step as written (with its macro call, if any)
    int line = 0;                      ///< its line in the file (the call's line for macro steps)
    int body_line = 0;                 ///< the line in the macro body, 0 outside macros
};

/// A parsed conversation file.
struct Conversation {
    std::string name;                         ///< the file name, for messages
    std::string client;                       ///< the `client` line
    std::vector<Transport> transports;        ///< the `transports` line
    std::vector<std::string> config;          ///< `config` lines: "key = value" for r2dsim's [ptu]
    std::optional<std::chrono::milliseconds> retry_reconnect;  ///< `retry_on_timeout reconnect D`
    std::vector<Step> steps;
};

/// Parses a conversation. Throws ConversationError ("NAME:LINE: ...") on an unknown step, a
/// missing or malformed operand, a step without a `-- source`, an unknown macro, a macro called
/// with the wrong number of arguments, or a missing `client`/`transports` line.
Conversation parse_conversation(std::string_view text, const std::string& name);

/// Reads and parses a file (the name in messages is the file's name).
Conversation load_conversation(const std::string& path);

}  // namespace r2d::interop::ptu
