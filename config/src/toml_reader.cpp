#include "r2d/config/toml_reader.hpp"

#include <fstream>
#include <sstream>

namespace r2d::config {

void TableReader::fail_at(const toml::source_region& src, std::string_view key, std::string_view what) const {
    std::ostringstream os;
    os << file_ << ':' << src.begin.line << ':' << src.begin.column << ": key '" << full(key) << "': " << what;
    throw ConfigFailure(os.str());
}

const toml::node* TableReader::find(std::string_view key) {
    used_.insert(std::string(key));
    return table_.get(key);
}

void TableReader::number(std::string_view key, double& out, double min, double max) {
    const toml::node* n = find(key);
    if (!n) return;
    std::optional<double> v;
    if (n->is_floating_point()) v = n->as_floating_point()->get();
    else if (n->is_integer()) v = static_cast<double>(n->as_integer()->get());
    if (!v) fail(*n, key, "expected a number");
    if (!std::isfinite(*v) || *v < min || *v > max) {
        std::ostringstream os;
        os << "value " << *v << " is outside " << min << ".." << max;
        fail(*n, key, os.str());
    }
    out = *v;
}

bool TableReader::integer_value(std::string_view key, std::int64_t& out, std::int64_t min, std::int64_t max) {
    const toml::node* n = find(key);
    if (!n) return false;
    if (!n->is_integer()) fail(*n, key, "expected an integer");
    const std::int64_t v = n->as_integer()->get();
    if (v < min || v > max) {
        std::ostringstream os;
        os << "value " << v << " is outside " << min << ".." << max;
        fail(*n, key, os.str());
    }
    out = v;
    return true;
}

void TableReader::boolean(std::string_view key, bool& out) {
    const toml::node* n = find(key);
    if (!n) return;
    if (!n->is_boolean()) fail(*n, key, "expected true or false");
    out = n->as_boolean()->get();
}

void TableReader::string(std::string_view key, std::string& out) {
    const toml::node* n = find(key);
    if (!n) return;
    if (!n->is_string()) fail(*n, key, "expected a string");
    const std::string& s = n->as_string()->get();
    for (const char c : s)
        if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7E)
            fail(*n, key, "only printable ASCII is allowed");
    out = s;
}

void TableReader::choice(std::string_view key, std::initializer_list<std::string_view> choices, int& out) {
    const toml::node* n = find(key);
    if (!n) return;
    if (n->is_string()) {
        int i = 0;
        for (const auto c : choices) {
            if (n->as_string()->get() == c) {
                out = i;
                return;
            }
            ++i;
        }
    }
    std::string what = "expected one of";
    for (const auto c : choices) what += " \"" + std::string(c) + "\"";
    fail(*n, key, what);
}

const toml::table* TableReader::table(std::string_view key) {
    const toml::node* n = find(key);
    if (!n) return nullptr;
    if (!n->is_table()) fail(*n, key, "expected a table");
    return n->as_table();
}

void TableReader::reject_unknown() const {
    for (const auto& [k, v] : table_) {
        if (used_.count(std::string(k.str())) == 0)
            fail_at(k.source().begin.line ? k.source() : v.source(), k.str(), "unknown key");
    }
}

Result<std::string> read_config_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return r2d::fail(path + ": cannot open the file");
    std::string text;
    char piece[16384];
    while (in.read(piece, sizeof piece) || in.gcount() > 0) {
        text.append(piece, static_cast<std::size_t>(in.gcount()));
        if (text.size() > kMaxConfigBytes)
            return r2d::fail(path + ": larger than " + std::to_string(kMaxConfigBytes >> 20) + " MiB: not a configuration");
    }
    if (in.bad()) return r2d::fail(path + ": read error");
    return text;
}

}  // namespace r2d::config
