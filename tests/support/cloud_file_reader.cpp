#include "support/cloud_file_reader.hpp"

#include <algorithm>
#include <bit>
#include <charconv>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace r2d::test::cloud_file {

std::size_t Column::values_in_row(std::size_t row) const {
    if (!is_list()) return count;
    if (row + 1 >= list_starts.size()) throw std::out_of_range("row " + std::to_string(row) + " of column " + name);
    return list_starts[row + 1] - list_starts[row];
}

const Value& Column::at(std::size_t row, std::size_t k) const {
    const std::size_t n = values_in_row(row);
    if (k >= n) throw std::out_of_range("value " + std::to_string(k) + " of row " + std::to_string(row) + " of column " + name);
    const std::size_t index = is_list() ? list_starts[row] + k : row * count + k;
    if (index >= values.size()) throw std::out_of_range("row " + std::to_string(row) + " of column " + name);
    return values[index];
}

const Column* Element::find(std::string_view column_name) const noexcept {
    for (const Column& c : columns)
        if (c.name == column_name) return &c;
    return nullptr;
}

const Column& Element::column(std::string_view column_name) const {
    if (const Column* c = find(column_name)) return *c;
    throw std::out_of_range("no column " + std::string(column_name) + " in element " + name);
}

std::vector<std::string> Element::column_names() const {
    std::vector<std::string> names;
    for (const Column& c : columns) names.push_back(c.name);
    return names;
}

std::vector<Value> Element::row(std::size_t index) const {
    std::vector<Value> out;
    for (const Column& c : columns)
        for (std::size_t k = 0, n = c.values_in_row(index); k < n; ++k) out.push_back(c.at(index, k));
    return out;
}

const Element* CloudFile::find(std::string_view element_name) const noexcept {
    for (const Element& e : elements)
        if (e.name == element_name) return &e;
    return nullptr;
}

const Element& CloudFile::element(std::string_view element_name) const {
    if (const Element* e = find(element_name)) return *e;
    throw std::out_of_range("no element " + std::string(element_name));
}

std::string ReadError::message() const {
    return (line > 0 ? "line " + std::to_string(line) : "byte " + std::to_string(byte_offset)) + ": " + reason;
}

namespace {

ReadError at_line(std::size_t line, std::string reason) { return ReadError{line, 0, std::move(reason)}; }
ReadError at_byte(std::uint64_t offset, std::string reason) { return ReadError{0, offset, std::move(reason)}; }

/// Walks the bytes line by line, counting lines from 1.
class Lines {
public:
    explicit Lines(std::string_view data) : data_(data) {}

    struct Line {
        std::string_view text;  ///< without the '\n'
        bool terminated = false;
    };
    /// The next line, or std::nullopt at the end of the data.
    std::optional<Line> next() {
        if (pos_ >= data_.size()) return std::nullopt;
        ++number_;
        const std::size_t end = data_.find('\n', pos_);
        Line line;
        if (end == std::string_view::npos) {
            line.text = data_.substr(pos_);
            pos_ = data_.size();
        } else {
            line.text = data_.substr(pos_, end - pos_);
            line.terminated = true;
            pos_ = end + 1;
        }
        return line;
    }
    [[nodiscard]] std::size_t number() const noexcept { return number_; }  ///< of the last line returned
    [[nodiscard]] std::size_t position() const noexcept { return pos_; }
    [[nodiscard]] std::string_view rest() const noexcept { return data_.substr(pos_); }

private:
    std::string_view data_;
    std::size_t pos_ = 0;
    std::size_t number_ = 0;
};

std::vector<std::string_view> split_words(std::string_view text) {
    std::vector<std::string_view> words;
    std::size_t i = 0;
    while (i < text.size()) {
        while (i < text.size() && (text[i] == ' ' || text[i] == '\t')) ++i;
        const std::size_t start = i;
        while (i < text.size() && text[i] != ' ' && text[i] != '\t') ++i;
        if (i > start) words.push_back(text.substr(start, i - start));
    }
    return words;
}

std::string in_quotes(std::string_view s) { return "'" + std::string(s) + "'"; }

/// A whole-word decimal unsigned integer (no sign, no spaces).
std::optional<std::uint64_t> parse_count(std::string_view word) {
    std::uint64_t value = 0;
    const auto [end, ec] = std::from_chars(word.data(), word.data() + word.size(), value);
    if (ec != std::errc() || end != word.data() + word.size()) return std::nullopt;
    return value;
}

std::string describe(ScalarType t) {
    switch (t.kind) {
    case ScalarKind::signed_integer: return "int" + std::to_string(8 * t.size_bytes);
    case ScalarKind::unsigned_integer: return "uint" + std::to_string(8 * t.size_bytes);
    case ScalarKind::floating: return "float" + std::to_string(8 * t.size_bytes);
    }
    return "?";
}

/// A text value of type `t`: integers in their type's range, floats parsed straight to their
/// width (a float32 parsed via double could round twice).
std::optional<Value> parse_value(std::string_view word, ScalarType t) {
    const char* first = word.data();
    const char* last = word.data() + word.size();
    switch (t.kind) {
    case ScalarKind::signed_integer: {
        std::int64_t v = 0;
        const auto [end, ec] = std::from_chars(first, last, v);
        if (ec != std::errc() || end != last) return std::nullopt;
        const std::int64_t max = t.size_bytes == 8 ? std::numeric_limits<std::int64_t>::max()
                                                   : (std::int64_t{1} << (8 * t.size_bytes - 1)) - 1;
        if (v > max || v < -max - 1) return std::nullopt;
        return Value(v);
    }
    case ScalarKind::unsigned_integer: {
        std::uint64_t v = 0;
        const auto [end, ec] = std::from_chars(first, last, v);
        if (ec != std::errc() || end != last) return std::nullopt;
        if (t.size_bytes < 8 && v >= (std::uint64_t{1} << (8 * t.size_bytes))) return std::nullopt;
        return Value(v);
    }
    case ScalarKind::floating:
        if (t.size_bytes == 4) {
            float v = 0.0F;
            const auto [end, ec] = std::from_chars(first, last, v);
            if (ec != std::errc() || end != last) return std::nullopt;
            return Value(static_cast<double>(v));
        } else {
            double v = 0.0;
            const auto [end, ec] = std::from_chars(first, last, v);
            if (ec != std::errc() || end != last) return std::nullopt;
            return Value(v);
        }
    }
    return std::nullopt;
}

/// A binary value of type `t` at `p` (t.size_bytes bytes).
Value decode_value(const unsigned char* p, ScalarType t, bool big_endian) {
    std::uint64_t u = 0;
    for (std::size_t i = 0; i < t.size_bytes; ++i) {
        const std::size_t byte = big_endian ? t.size_bytes - 1 - i : i;
        u |= static_cast<std::uint64_t>(p[byte]) << (8 * i);
    }
    switch (t.kind) {
    case ScalarKind::unsigned_integer: return Value(u);
    case ScalarKind::signed_integer:
        if (t.size_bytes < 8 && ((u >> (8 * t.size_bytes - 1)) & 1U) != 0) u |= ~std::uint64_t{0} << (8 * t.size_bytes);
        return Value(std::bit_cast<std::int64_t>(u));
    case ScalarKind::floating:
        if (t.size_bytes == 4) return Value(static_cast<double>(std::bit_cast<float>(static_cast<std::uint32_t>(u))));
        return Value(std::bit_cast<double>(u));
    }
    return Value(0.0);
}

// ------------------------------------------------------------------------------------------ PLY

std::optional<ScalarType> ply_type(std::string_view name) {
    using K = ScalarKind;
    static constexpr std::pair<std::string_view, ScalarType> table[] = {
        {"char", {K::signed_integer, 1}},   {"int8", {K::signed_integer, 1}},    {"uchar", {K::unsigned_integer, 1}},
        {"uint8", {K::unsigned_integer, 1}}, {"short", {K::signed_integer, 2}},  {"int16", {K::signed_integer, 2}},
        {"ushort", {K::unsigned_integer, 2}}, {"uint16", {K::unsigned_integer, 2}}, {"int", {K::signed_integer, 4}},
        {"int32", {K::signed_integer, 4}},   {"uint", {K::unsigned_integer, 4}}, {"uint32", {K::unsigned_integer, 4}},
        {"float", {K::floating, 4}},         {"float32", {K::floating, 4}},      {"double", {K::floating, 8}},
        {"float64", {K::floating, 8}},
    };
    for (const auto& [n, t] : table)
        if (n == name) return t;
    return std::nullopt;
}

/// The text after a "comment" or "obj_info" keyword (one separating space dropped).
std::string text_after(std::string_view line, std::string_view keyword) {
    std::string_view rest = line.substr(keyword.size());
    if (!rest.empty() && (rest.front() == ' ' || rest.front() == '\t')) rest.remove_prefix(1);
    return std::string(rest);
}

std::optional<ReadError> read_ply_binary(std::string_view body, std::size_t body_offset, bool big_endian, CloudFile& file) {
    const auto* bytes = reinterpret_cast<const unsigned char*>(body.data());
    std::size_t pos = 0;
    const auto need = [&](std::size_t n, const Element& e, std::uint64_t row, const Column& c) -> std::optional<ReadError> {
        if (body.size() - pos >= n) return std::nullopt;
        return at_byte(body_offset + pos, "too few bytes: the file ends inside row " + std::to_string(row) + " of element " + e.name +
                                              " (property " + c.name + "), " + std::to_string(body.size() - pos) + " bytes left");
    };
    for (Element& e : file.elements) {
        // Without lists a row has a fixed size: refuse an impossible count before allocating.
        bool fixed = true;
        std::size_t row_bytes = 0;
        for (const Column& c : e.columns) {
            fixed = fixed && !c.is_list();
            row_bytes += c.type.size_bytes;
        }
        if (fixed && row_bytes > 0 && e.count > (body.size() - pos) / row_bytes) {
            return at_byte(body_offset + pos, "too few bytes: element " + e.name + " declares " + std::to_string(e.count) + " rows of " +
                                                  std::to_string(row_bytes) + " bytes, " + std::to_string(body.size() - pos) + " bytes left");
        }
        for (Column& c : e.columns) {
            c.values.reserve(fixed ? e.count : 0);
            if (c.is_list()) c.list_starts.assign(1, 0);
        }
        for (std::uint64_t row = 0; row < e.count; ++row) {
            for (Column& c : e.columns) {
                if (c.is_list()) {
                    if (auto error = need(c.list_count_type->size_bytes, e, row, c)) return error;
                    const Value n = decode_value(bytes + pos, *c.list_count_type, big_endian);
                    pos += c.list_count_type->size_bytes;
                    if (const auto* s = std::get_if<std::int64_t>(&n); s && *s < 0)
                        return at_byte(body_offset + pos, "negative list length " + std::to_string(*s) + " in row " + std::to_string(row) +
                                                              " of element " + e.name + " (property " + c.name + ")");
                    const std::uint64_t items = std::holds_alternative<std::int64_t>(n) ? static_cast<std::uint64_t>(std::get<std::int64_t>(n))
                                                                                        : std::get<std::uint64_t>(n);
                    if (items > (body.size() - pos) / c.type.size_bytes)
                        return at_byte(body_offset + pos, "too few bytes: a list of " + std::to_string(items) + " in row " + std::to_string(row) +
                                                              " of element " + e.name + " (property " + c.name + "), " +
                                                              std::to_string(body.size() - pos) + " bytes left");
                    for (std::uint64_t k = 0; k < items; ++k) {
                        c.values.push_back(decode_value(bytes + pos, c.type, big_endian));
                        pos += c.type.size_bytes;
                    }
                    c.list_starts.push_back(c.values.size());
                } else {
                    if (auto error = need(c.type.size_bytes, e, row, c)) return error;
                    c.values.push_back(decode_value(bytes + pos, c.type, big_endian));
                    pos += c.type.size_bytes;
                }
            }
        }
    }
    if (pos != body.size())
        return at_byte(body_offset + pos, std::to_string(body.size() - pos) + " trailing bytes after the last element");
    return std::nullopt;
}

std::optional<ReadError> read_ply_ascii(Lines& lines, CloudFile& file) {
    for (Element& e : file.elements) {
        bool lists = false;
        for (Column& c : e.columns) {
            if (c.is_list()) c.list_starts.assign(1, 0);
            lists = lists || c.is_list();
        }
        for (std::uint64_t row = 0; row < e.count; ++row) {
            const auto line = lines.next();
            if (!line)
                return at_line(lines.number() + 1, "the file ends before row " + std::to_string(row) + " of element " + e.name + " (" +
                                                       std::to_string(e.count) + " declared)");
            const auto words = split_words(line->text);
            std::size_t w = 0;
            for (Column& c : e.columns) {
                std::uint64_t items = 1;
                if (c.is_list()) {
                    if (w >= words.size()) {
                        w = words.size() + 1;  // reported below as a wrong number of values
                        break;
                    }
                    const auto n = parse_value(words[w], *c.list_count_type);
                    if (!n)
                        return at_line(lines.number(), "unparsable list length " + in_quotes(words[w]) + " for property " + c.name + " (" +
                                                           describe(*c.list_count_type) + ")");
                    if (const auto* s = std::get_if<std::int64_t>(&*n); s && *s < 0)
                        return at_line(lines.number(), "negative list length " + std::to_string(*s) + " for property " + c.name);
                    items = std::holds_alternative<std::int64_t>(*n) ? static_cast<std::uint64_t>(std::get<std::int64_t>(*n))
                                                                     : std::get<std::uint64_t>(*n);
                    ++w;
                }
                if (items > words.size() - w) {
                    w = words.size() + 1;  // reported below as a wrong number of values
                    break;
                }
                for (std::uint64_t k = 0; k < items; ++k, ++w) {
                    const auto v = parse_value(words[w], c.type);
                    if (!v)
                        return at_line(lines.number(), "unparsable value " + in_quotes(words[w]) + " for property " + c.name + " (" +
                                                           describe(c.type) + ") of element " + e.name);
                    c.values.push_back(*v);
                }
                if (c.is_list()) c.list_starts.push_back(c.values.size());
            }
            if (w != words.size()) {
                return at_line(lines.number(), "wrong number of values for row " + std::to_string(row) + " of element " + e.name + ": " +
                                                   std::to_string(words.size()) + " on the line, " +
                                                   (lists ? "which does not match its properties and list lengths"
                                                          : "its properties take " + std::to_string(e.columns.size())));
            }
        }
    }
    if (!lines.rest().empty()) return at_line(lines.number() + 1, "trailing data after the last element");
    return std::nullopt;
}

}  // namespace

ReadResult read_ply(std::string_view bytes) {
    Lines lines(bytes);
    CloudFile file;
    file.format = Format::ply;
    const auto magic = lines.next();
    if (!magic || magic->text != "ply" || !magic->terminated) {
        if (magic && magic->text == "ply\r") return at_line(1, "a carriage return ends the magic line (header lines end with \\n only)");
        return at_line(1, "missing magic line 'ply'");
    }
    const auto format_line = lines.next();
    if (!format_line) return at_line(2, "the file ends before the format line");
    {
        if (format_line->text.find('\r') != std::string_view::npos)
            return at_line(2, "a carriage return ends the format line (header lines end with \\n only)");
        if (!format_line->terminated) return at_line(2, "the file ends after the format line");
        const auto words = split_words(format_line->text);
        if (words.empty() || words[0] != "format") return at_line(2, "the second line must be the format line, found " + in_quotes(format_line->text));
        if (words.size() != 3) return at_line(2, "the format line must be 'format <encoding> <version>'");
        if (words[1] == "ascii") file.encoding = Encoding::ascii;
        else if (words[1] == "binary_little_endian") file.encoding = Encoding::binary_little_endian;
        else if (words[1] == "binary_big_endian") file.encoding = Encoding::binary_big_endian;
        else return at_line(2, "unknown format " + in_quotes(words[1]) + " (ascii, binary_little_endian or binary_big_endian)");
        if (words[2] != "1.0") return at_line(2, "unknown format version " + in_quotes(words[2]) + " (only 1.0 exists)");
        file.format_version = std::string(words[2]);
    }
    bool ended = false;
    while (!ended) {
        const auto line = lines.next();
        if (!line) return at_line(lines.number() + 1, "the header has no end_header line");
        const std::size_t n = lines.number();
        if (line->text.find('\r') != std::string_view::npos) return at_line(n, "a carriage return in the header (header lines end with \\n only)");
        const auto words = split_words(line->text);
        if (words.empty()) return at_line(n, "an empty line in the header");
        const std::string_view keyword = words[0];
        if (keyword == "comment") {
            file.comments.push_back(text_after(line->text, "comment"));
        } else if (keyword == "obj_info") {
            file.obj_info.push_back(text_after(line->text, "obj_info"));
        } else if (keyword == "element") {
            if (words.size() != 3) return at_line(n, "an element line must be 'element <name> <count>'");
            const auto count = parse_count(words[2]);
            if (!count) return at_line(n, "bad count " + in_quotes(words[2]) + " for element " + std::string(words[1]));
            for (const Element& e : file.elements)
                if (e.name == words[1]) return at_line(n, "duplicate element name " + in_quotes(words[1]));
            file.elements.push_back(Element{std::string(words[1]), *count, {}});
        } else if (keyword == "property") {
            if (file.elements.empty()) return at_line(n, "a property before any element");
            Element& e = file.elements.back();
            Column c;
            if (words.size() >= 2 && words[1] == "list") {
                if (words.size() != 5) return at_line(n, "a list property must be 'property list <count type> <item type> <name>'");
                const auto count_type = ply_type(words[2]);
                if (!count_type) return at_line(n, "unknown property type " + in_quotes(words[2]));
                if (count_type->kind == ScalarKind::floating) return at_line(n, "a list's count type must be an integer type, not " + in_quotes(words[2]));
                const auto item_type = ply_type(words[3]);
                if (!item_type) return at_line(n, "unknown property type " + in_quotes(words[3]));
                c.list_count_type = count_type;
                c.type = *item_type;
                c.type_name = std::string(words[3]);
                c.name = std::string(words[4]);
            } else {
                if (words.size() != 3) return at_line(n, "a property line must be 'property <type> <name>'");
                const auto type = ply_type(words[1]);
                if (!type) return at_line(n, "unknown property type " + in_quotes(words[1]));
                c.type = *type;
                c.type_name = std::string(words[1]);
                c.name = std::string(words[2]);
            }
            if (e.find(c.name)) return at_line(n, "duplicate property name " + in_quotes(c.name) + " in element " + e.name);
            e.columns.push_back(std::move(c));
        } else if (keyword == "end_header") {
            if (line->text != "end_header") return at_line(n, "the end_header line must hold nothing else");
            if (!line->terminated) return at_line(n, "end_header must be followed by a newline");
            ended = true;
        } else if (keyword == "format") {
            return at_line(n, "a second format line");
        } else if (keyword == "ply") {
            return at_line(n, "a second magic line");
        } else {
            return at_line(n, "unknown header keyword " + in_quotes(keyword));
        }
    }
    file.header_bytes = lines.position();
    const std::optional<ReadError> error = file.encoding == Encoding::ascii
                                               ? read_ply_ascii(lines, file)
                                               : read_ply_binary(lines.rest(), lines.position(), file.encoding == Encoding::binary_big_endian, file);
    if (error) return *error;
    return file;
}

// ------------------------------------------------------------------------------------------ PCD

ReadResult read_pcd(std::string_view bytes) {
    static constexpr std::array<std::string_view, 10> order = {"VERSION", "FIELDS", "SIZE", "TYPE", "COUNT",
                                                              "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};
    Lines lines(bytes);
    CloudFile file;
    file.format = Format::pcd;
    PcdHeader pcd;
    Element points{"points", 0, {}};
    std::vector<std::size_t> sizes;
    std::size_t next = 0;
    while (next < order.size()) {
        const auto line = lines.next();
        if (!line) return at_line(lines.number() + 1, "the header ends before " + std::string(order[next]));
        const std::size_t n = lines.number();
        if (line->text.find('\r') != std::string_view::npos) return at_line(n, "a carriage return in the header (header lines end with \\n only)");
        if (!line->terminated) return at_line(n, "the header ends without a newline");
        if (line->text.starts_with('#')) {
            file.comments.emplace_back(line->text.substr(1));
            continue;
        }
        const auto words = split_words(line->text);
        if (words.empty()) return at_line(n, "an empty line in the header");
        const std::string_view key = words[0];
        if (key != order[next]) {
            if (std::find(order.begin(), order.end(), key) != order.end())
                return at_line(n, std::string(order[next]) + " expected, found " + std::string(key) +
                                      " (the entries are VERSION FIELDS SIZE TYPE COUNT WIDTH HEIGHT VIEWPOINT POINTS DATA, in this order)");
            return at_line(n, "unknown header entry " + in_quotes(key));
        }
        const std::vector<std::string_view> values(words.begin() + 1, words.end());
        const std::size_t fields = points.columns.size();
        const auto per_field = [&]() -> std::optional<ReadError> {
            if (values.size() == fields) return std::nullopt;
            return at_line(n, std::string(key) + " has " + std::to_string(values.size()) + " entries for " + std::to_string(fields) + " fields");
        };
        const auto one_count = [&](std::uint64_t& out) -> std::optional<ReadError> {
            if (values.size() != 1) return at_line(n, std::string(key) + " takes one number");
            const auto v = parse_count(values[0]);
            if (!v) return at_line(n, "bad " + std::string(key) + " " + in_quotes(values[0]));
            out = *v;
            return std::nullopt;
        };
        switch (next) {
        case 0:  // VERSION
            if (values.size() != 1 || (values[0] != "0.7" && values[0] != ".7"))
                return at_line(n, "unsupported VERSION " + in_quotes(line->text.substr(key.size())) + " (this reader reads 0.7)");
            pcd.version = std::string(values[0]);
            break;
        case 1:  // FIELDS
            if (values.empty()) return at_line(n, "FIELDS names no field");
            for (const std::string_view name : values) {
                if (name != "_" && points.find(name)) return at_line(n, "duplicate field name " + in_quotes(name));
                Column c;
                c.name = std::string(name);
                points.columns.push_back(std::move(c));
            }
            break;
        case 2:  // SIZE
            if (auto error = per_field()) return *error;
            for (std::size_t i = 0; i < fields; ++i) {
                const auto size = parse_count(values[i]);
                if (!size || (*size != 1 && *size != 2 && *size != 4 && *size != 8))
                    return at_line(n, "SIZE of field " + points.columns[i].name + " must be 1, 2, 4 or 8, not " + in_quotes(values[i]));
                sizes.push_back(static_cast<std::size_t>(*size));
            }
            break;
        case 3:  // TYPE
            if (auto error = per_field()) return *error;
            for (std::size_t i = 0; i < fields; ++i) {
                Column& c = points.columns[i];
                if (values[i] == "I") c.type.kind = ScalarKind::signed_integer;
                else if (values[i] == "U") c.type.kind = ScalarKind::unsigned_integer;
                else if (values[i] == "F") c.type.kind = ScalarKind::floating;
                else return at_line(n, "TYPE of field " + c.name + " must be I, U or F, not " + in_quotes(values[i]));
                c.type.size_bytes = sizes[i];
                if (c.type.kind == ScalarKind::floating && sizes[i] != 4 && sizes[i] != 8)
                    return at_line(n, "field " + c.name + ": TYPE F needs SIZE 4 or 8, not " + std::to_string(sizes[i]));
                c.type_name = std::string(values[i]) + std::to_string(sizes[i]);
            }
            break;
        case 4:  // COUNT
            if (auto error = per_field()) return *error;
            for (std::size_t i = 0; i < fields; ++i) {
                const auto count = parse_count(values[i]);
                // The cap keeps the sizes summed below from overflowing; no real field comes near it.
                if (!count || *count < 1 || *count > (std::uint64_t{1} << 32))
                    return at_line(n, "COUNT of field " + points.columns[i].name + " must be a number in [1, 2^32], not " + in_quotes(values[i]));
                points.columns[i].count = static_cast<std::size_t>(*count);
            }
            break;
        case 5:
            if (auto error = one_count(pcd.width)) return *error;
            break;
        case 6:
            if (auto error = one_count(pcd.height)) return *error;
            break;
        case 7:  // VIEWPOINT
            if (values.size() != 7) return at_line(n, "VIEWPOINT takes 7 numbers (tx ty tz qw qx qy qz), not " + std::to_string(values.size()));
            for (std::size_t i = 0; i < 7; ++i) {
                const auto v = parse_value(values[i], ScalarType{ScalarKind::floating, 8});
                if (!v) return at_line(n, "bad VIEWPOINT number " + in_quotes(values[i]));
                pcd.viewpoint[i] = std::get<double>(*v);
            }
            break;
        case 8:  // POINTS
            if (auto error = one_count(pcd.points)) return *error;
            if (pcd.height != 0 && pcd.width > std::numeric_limits<std::uint64_t>::max() / pcd.height)
                return at_line(n, "WIDTH * HEIGHT overflows");
            if (pcd.width * pcd.height != pcd.points)
                return at_line(n, "POINTS " + std::to_string(pcd.points) + " is not WIDTH * HEIGHT = " + std::to_string(pcd.width) + " * " +
                                      std::to_string(pcd.height));
            break;
        case 9:  // DATA
            if (values.size() != 1) return at_line(n, "DATA takes one word: ascii, binary or binary_compressed");
            if (values[0] == "ascii") file.encoding = Encoding::ascii;
            else if (values[0] == "binary") file.encoding = Encoding::binary_little_endian;
            else if (values[0] == "binary_compressed") return at_line(n, "DATA binary_compressed is not supported by this reader");
            else return at_line(n, "unknown DATA " + in_quotes(values[0]) + " (ascii, binary or binary_compressed)");
            break;
        default: break;
        }
        ++next;
    }
    file.header_bytes = lines.position();
    file.format_version = pcd.version;
    points.count = pcd.points;
    std::size_t values_per_point = 0;
    std::size_t point_bytes = 0;
    for (const Column& c : points.columns) {
        values_per_point += c.count;
        point_bytes += c.count * c.type.size_bytes;
    }

    if (file.encoding == Encoding::binary_little_endian) {
        const std::string_view body = lines.rest();
        const auto* data = reinterpret_cast<const unsigned char*>(body.data());
        if (pcd.points > body.size() / point_bytes || pcd.points * point_bytes > body.size())
            return at_byte(file.header_bytes + body.size(), "too few bytes: " + std::to_string(pcd.points) + " points of " +
                                                                std::to_string(point_bytes) + " bytes, the body has " + std::to_string(body.size()));
        const std::size_t used = static_cast<std::size_t>(pcd.points) * point_bytes;
        if (body.size() != used)
            return at_byte(file.header_bytes + used, std::to_string(body.size() - used) + " trailing bytes after the last point");
        for (Column& c : points.columns) c.values.reserve(static_cast<std::size_t>(pcd.points) * c.count);
        std::size_t pos = 0;
        for (std::uint64_t i = 0; i < pcd.points; ++i)
            for (Column& c : points.columns)
                for (std::size_t k = 0; k < c.count; ++k, pos += c.type.size_bytes) c.values.push_back(decode_value(data + pos, c.type, false));
    } else {
        for (std::uint64_t i = 0; i < pcd.points; ++i) {
            const auto line = lines.next();
            if (!line)
                return at_line(lines.number() + 1, "the file ends before point " + std::to_string(i) + " (" + std::to_string(pcd.points) +
                                                       " declared)");
            const auto words = split_words(line->text);
            if (words.size() != values_per_point)
                return at_line(lines.number(), "wrong number of values for point " + std::to_string(i) + ": " + std::to_string(words.size()) +
                                                   ", the fields take " + std::to_string(values_per_point));
            std::size_t w = 0;
            for (Column& c : points.columns)
                for (std::size_t k = 0; k < c.count; ++k, ++w) {
                    const auto v = parse_value(words[w], c.type);
                    if (!v)
                        return at_line(lines.number(), "unparsable value " + in_quotes(words[w]) + " for field " + c.name + " (" + describe(c.type) + ")");
                    c.values.push_back(*v);
                }
        }
        if (!lines.rest().empty()) return at_line(lines.number() + 1, "trailing data after the last point");
    }
    file.elements.push_back(std::move(points));
    file.pcd = pcd;
    return file;
}

ReadResult read_cloud_file(std::string_view bytes) { return bytes.starts_with("ply") ? read_ply(bytes) : read_pcd(bytes); }

ReadResult read_cloud_file_at(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return at_byte(0, "cannot open " + path.string());
    std::ostringstream content;
    content << in.rdbuf();
    if (in.bad()) return at_byte(0, "cannot read " + path.string());
    return read_cloud_file(std::string_view(content.str()));
}

}  // namespace r2d::test::cloud_file
