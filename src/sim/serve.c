/* serve — placeholder until the pty emulator lands; refuses clearly. */
#include "sim/serve.h"

#include <stdio.h>

int tcsim_serve_main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    fprintf(stderr, "tcal-sim serve: not available in this build\n");
    return 2;
}
