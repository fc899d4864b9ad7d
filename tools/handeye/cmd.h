/*
 * cmd.h: how a subcommand of the offline `handeye` tool is declared.
 *
 * A file tools/handeye/cmd_WHAT.c (or .cc) defines each of its commands as
 *
 *     HANDEYE_COMMAND(decode_tracker, "decode a tracker recording to TUM")
 *     {
 *             ... argc/argv as for main(), argv[0] is the command name ...
 *     }
 *
 * at the start of a line; the build collects these lines into the dispatch
 * table of main.c. An underscore in the name is typed as '-' on the command
 * line (decode-tracker). Exit status per INTERFACES.md: 0 ok, 1 rejected or
 * failed (JSON still printed), 2 bad usage or unreadable input (one line on
 * stderr naming the file and line).
 */
#ifndef HANDEYE_CMD_H
#define HANDEYE_CMD_H

#ifdef __cplusplus
#define HANDEYE_EXTERN_C extern "C"
#else
#define HANDEYE_EXTERN_C
#endif

#define HANDEYE_COMMAND(name, help) HANDEYE_EXTERN_C int handeye_cmd_##name(int argc, char **argv)

enum { HANDEYE_EXIT_OK = 0, HANDEYE_EXIT_REJECTED = 1, HANDEYE_EXIT_USAGE = 2 };

#endif
