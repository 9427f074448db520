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
