/* main — trackcald: argument parsing, configuration, start-up. */
#include "daemon/config.h"
#include "daemon/log.h"

#include <stdio.h>
#include <string.h>

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    tcd_log_init(TCD_LOG_INFO, 0);
    tcd_err("not yet implemented");
    return 1;
}
