// The one translation unit that compiles CLI11 (include/r2d/common/cli.hpp says why).
#include "r2d/common/cli.hpp"

#include <CLI/CLI.hpp>

#include <deque>

namespace r2d::cli {

Check range(int lo, int hi) { return Check{Check::Kind::int_range, double(lo), double(hi), {}}; }
Check range(double lo, double hi) { return Check{Check::Kind::real_range, lo, hi, {}}; }
Check positive() { return Check{Check::Kind::positive, 0, 0, {}}; }
Check non_negative() { return Check{Check::Kind::non_negative, 0, 0, {}}; }
Check one_of(std::vector<std::string> allowed) { return Check{Check::Kind::one_of, 0, 0, std::move(allowed)}; }
Check existing_file() { return Check{Check::Kind::existing_file, 0, 0, {}}; }

namespace {

// CLI11's PositiveNumber and NonNegativeNumber are ranges up to DBL_MAX, and say so in all its
// 309 digits; these say what the value must be.
CLI::Validator sign_check(bool strictly_positive) {
    const char* const wanted = strictly_positive ? "greater than 0" : "0 or greater";
    return CLI::Validator(
        [strictly_positive, wanted](std::string& input) -> std::string {
            double value = 0.0;
            if (!CLI::detail::lexical_cast(input, value)) return "Value " + input + " is not a number";
            const bool ok = strictly_positive ? value > 0.0 : value >= 0.0;
            return ok ? std::string{} : "Value " + input + " is not " + std::string(wanted);
        },
        strictly_positive ? "POSITIVE" : "NONNEGATIVE");
}

CLI::Validator validator_of(const Check& c) {
    switch (c.kind) {
    case Check::Kind::int_range: return CLI::Range(static_cast<long long>(c.low), static_cast<long long>(c.high));
    case Check::Kind::real_range: return CLI::Range(c.low, c.high);
    case Check::Kind::positive: return sign_check(true);
    case Check::Kind::non_negative: return sign_check(false);
    case Check::Kind::one_of: return CLI::IsMember(c.allowed);
    case Check::Kind::existing_file: return CLI::ExistingFile;
    }
    return CLI::Validator();
}

}  // namespace

Option* Option::check(const Check& c) {
    impl_->check(validator_of(c));
    return this;
}
Option* Option::required() {
    impl_->required();
    return this;
}
Option* Option::excludes(Option* other) {
    impl_->excludes(other->impl_);
    return this;
}
Option* Option::needs(Option* other) {
    impl_->needs(other->impl_);
    return this;
}
Option* Option::capture_default_str() {
    impl_->capture_default_str();
    return this;
}
Option* Option::delimiter(char separator) {
    impl_->delimiter(separator);
    return this;
}
std::size_t Option::count() const { return impl_->count(); }

// The facades live as long as the program's App; deques keep their addresses stable.
struct App::Owned {
    std::unique_ptr<CLI::App> app;
    std::deque<Option> options;
    std::deque<std::unique_ptr<App>> subcommands;
};

App::App(const std::string& description)
    : owned_(std::make_unique<Owned>()), impl_(nullptr), root_(this) {
    owned_->app = std::make_unique<CLI::App>(description);
    impl_ = owned_->app.get();
}
App::App(CLI::App* impl, App* root) : impl_(impl), root_(root) {}
App::~App() = default;

Option* App::keep(CLI::Option* o) { return &root_->owned_->options.emplace_back(o); }

template <class T>
Option* App::add_option(const std::string& names, T& value, const std::string& help) {
    return keep(impl_->add_option(names, value, help));
}

Option* App::add_flag(const std::string& names, bool& value, const std::string& help) {
    return keep(impl_->add_flag(names, value, help));
}

App* App::add_subcommand(const std::string& name, const std::string& description) {
    CLI::App* sub = impl_->add_subcommand(name, description);
    return root_->owned_->subcommands.emplace_back(new App(sub, root_)).get();
}
App* App::require_subcommand(int n) {
    impl_->require_subcommand(n);
    return this;
}
App* App::prefix_command() {
    impl_->prefix_command();
    return this;
}
App* App::fallthrough() {
    impl_->fallthrough();
    return this;
}
std::vector<std::string> App::remaining() const { return impl_->remaining(); }
App::operator bool() const { return static_cast<bool>(*impl_); }

std::optional<int> App::parse(int argc, const char* const* argv) {
    try {
        impl_->parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return impl_->exit(e);
    }
    return std::nullopt;
}

// The value types the programs bind; a program binding another one fails to link until its line
// is added here.
#define R2D_CLI_OPTION_TYPE(...) \
    template Option* App::add_option<__VA_ARGS__>(const std::string&, __VA_ARGS__&, const std::string&);
R2D_CLI_OPTION_TYPE(std::string)
R2D_CLI_OPTION_TYPE(bool)
R2D_CLI_OPTION_TYPE(int)
R2D_CLI_OPTION_TYPE(unsigned long)
R2D_CLI_OPTION_TYPE(double)
R2D_CLI_OPTION_TYPE(std::optional<int>)
R2D_CLI_OPTION_TYPE(std::optional<unsigned long>)
R2D_CLI_OPTION_TYPE(std::optional<double>)
R2D_CLI_OPTION_TYPE(std::vector<std::string>)
R2D_CLI_OPTION_TYPE(std::vector<unsigned long>)
R2D_CLI_OPTION_TYPE(std::vector<double>)
#undef R2D_CLI_OPTION_TYPE

}  // namespace r2d::cli
