// capi.hh: the one exception barrier of the solver's C API (STYLE.md item 9,
// ONNX Runtime's API_IMPL_BEGIN/END): every extern "C" body that can throw
// runs inside capi_guard, so no exception crosses handeye.h.
#ifndef HE_CAPI_HH
#define HE_CAPI_HH

#include <cerrno>
#include <exception>
#include <new>
#include <string>

namespace he
{

// Runs body() (which returns 0 or a negative errno value) and maps an escaping
// exception to -ENOMEM ("out of memory") or -EIO ("WHAT: e.what()" / "WHAT"),
// the message stored in err. Never throws.
template <class F> int capi_guard(std::string &err, const char *what, F &&body) noexcept
{
	try {
		return body();
	} catch (const std::bad_alloc &) {
		err.clear(); // a short literal below: assign without allocating more
		err.assign("out of memory");
		return -ENOMEM;
	} catch (const std::exception &e) {
		try {
			err = std::string(what) + ": " + e.what();
		} catch (...) {
			err.clear();
		}
	} catch (...) {
		try {
			err = what;
		} catch (...) {
			err.clear();
		}
	}
	return -EIO;
}

} // namespace he

#endif
