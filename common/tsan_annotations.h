// Happens-before annotations for ThreadSanitizer. Debian's libtbb is not instrumented, so
// TSan cannot see the synchronisation by which TBB hands a pipeline item from one thread
// to the next. Marking each hand-off explicitly lets a TSan build check our own code
// for races without blanket suppressions. Outside TSan builds these compile to nothing.
#pragma once

#if defined(__SANITIZE_THREAD__)
#define ENDOCP_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define ENDOCP_TSAN 1
#endif
#endif

#ifdef ENDOCP_TSAN
extern "C" void __tsan_acquire(void* addr);
extern "C" void __tsan_release(void* addr);
// Everything this thread did before HandOff(p) is visible after another's Receive(p).
#define ENDOCP_HAND_OFF(p) __tsan_release(const_cast<void*>(static_cast<const void*>(p)))
#define ENDOCP_RECEIVE(p) __tsan_acquire(const_cast<void*>(static_cast<const void*>(p)))
#else
#define ENDOCP_HAND_OFF(p) ((void)0)
#define ENDOCP_RECEIVE(p) ((void)0)
#endif

#include <utility>

namespace endocp {

// TbbBody(f): the loop or filter body to give TBB in place of f. TBB copies a body inside
// its templates, after the caller's last hand-off, and a worker reads that copy ordered
// only by libtbb's uninstrumented synchronisation, so TSan would report f's captures. In
// TSan builds TbbBody(f) is a pointer to f: the hand-off happens when it is made, and its
// call reads the pointer uninstrumented and receives the hand-off before running f, whose
// captures were all written before. f must outlive TBB's use (pass a temporary lambda
// inside the TBB call expression). Outside TSan builds TbbBody(f) is f itself.
#ifdef ENDOCP_TSAN
inline int tbb_body_token = 0;

template <class F, class M = decltype(&F::operator())>
struct TsanTbbBody;
template <class F, class R, class C, class... A>
struct TsanTbbBody<F, R (C::*)(A...) const> {
  const F* f;
  __attribute__((no_sanitize("thread"))) R operator()(A... a) const {
    __tsan_acquire(&tbb_body_token);
    return (*f)(std::forward<A>(a)...);
  }
};

template <class F>
TsanTbbBody<F> TbbBody(const F& f) {
  __tsan_release(&tbb_body_token);
  return {&f};
}
#else
template <class F>
const F& TbbBody(const F& f) {
  return f;
}
#endif

}  // namespace endocp
