/* cliopt — one rule for every tool's command line: an option that takes a value refuses an
 * empty one as a usage error ("--output ''" is an unset variable in a script, not a file
 * name; "none" is how to switch something off), the way trackcald does. */
#ifndef TC_CLIOPT_H
#define TC_CLIOPT_H

#include <getopt.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>

/* After getopt_long returned c with longindex li (-1 when a short option matched): 1 and a
 * message "PROG: --name: empty value" if the option's value is empty, else 0. */
static inline int tc_cli_empty_value(const char *prog, int c, const struct option *lo, int li)
{
    if (!optarg || optarg[0] != '\0')
        return 0;
    if (li >= 0)
        fprintf(stderr, "%s: --%s: empty value\n", prog, lo[li].name);
    else
        fprintf(stderr, "%s: -%c: empty value\n", prog, c);
    return 1;
}

/* After writing results to standard output: 1 and "PROG: write error on standard output" if
 * a write failed (a full disk, /dev/full, a closed pipe), else 0. A short output is not a
 * success. */
static inline int tc_cli_stdout_failed(const char *prog)
{
    if (fflush(stdout) == 0 && !ferror(stdout))
        return 0;
    fprintf(stderr, "%s: write error on standard output\n", prog);
    return 1;
}

/* Install handler for sig, unless the caller ignores sig (nohup; a background job of a
 * script, which the shell starts with SIGINT ignored): that choice is the caller's. */
static inline void tc_cli_catch_signal(int sig, void (*handler)(int))
{
    struct sigaction old, sa;
    if (sigaction(sig, NULL, &old) == 0 && old.sa_handler == SIG_IGN)
        return;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = handler;
    sigemptyset(&sa.sa_mask);
    sigaction(sig, &sa, NULL);
}

#endif
