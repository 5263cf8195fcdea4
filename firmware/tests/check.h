/* The C tests' one assertion: print where and what, count, go on (a test reports all failures). */
#ifndef TESTS_CHECK_H
#define TESTS_CHECK_H

#include <stdio.h>

extern int check_failures;
extern int check_count;

#define CHECK(cond, ...)                                                  \
    do {                                                                  \
        check_count++;                                                    \
        if (!(cond)) {                                                    \
            check_failures++;                                             \
            fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond); \
            fprintf(stderr, __VA_ARGS__);                                 \
            fputc('\n', stderr);                                          \
        }                                                                 \
    } while (0)

#define CHECK_EQ(a, b)                                                    \
    CHECK((long long)(a) == (long long)(b), "%s = %lld, expected %lld", #a, (long long)(a), (long long)(b))

/* The summary line the pytest wrapper reads, and the exit status. */
#define CHECK_DONE(name)                                                  \
    (printf("%s: %d checks, %d failed\n", name, check_count, check_failures), check_failures ? 1 : 0)

#define CHECK_GLOBALS int check_failures, check_count

#endif
