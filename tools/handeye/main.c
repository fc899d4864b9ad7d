/*
 * main.c: the offline `handeye` tool's dispatcher. The command table comes
 * from the HANDEYE_COMMAND lines of tools/handeye/cmd_*.c[c] (see cmd.h).
 */
#include <stdio.h>
#include <string.h>

#include "handeye.h"
#include "tools/handeye/cmd.h"

#define X(name, help) HANDEYE_COMMAND(name, help);
#include "handeye_commands.h"
#undef X

struct command {
	const char *name; /* with '_' as on the command line: '-' */
	const char *help;
	int (*run)(int argc, char **argv);
};

static const struct command commands[] = {
#define X(name, help) {#name, help, handeye_cmd_##name},
#include "handeye_commands.h"
#undef X
    {NULL, NULL, NULL},
};

/* Compares a typed command with a table name, '-' matching '_'. */
static int name_matches(const char *typed, const char *name)
{
	for (; *typed && *name; typed++, name++) {
		char c = *typed == '-' ? '_' : *typed;
		if (c != *name) {
			return 0;
		}
	}
	return *typed == '\0' && *name == '\0';
}

static void usage(FILE *f)
{
	fprintf(f, "usage: handeye COMMAND [ARGS...]\n\ncommands:\n");
	for (const struct command *c = commands; c->name; c++) {
		char shown[64];
		snprintf(shown, sizeof(shown), "%s", c->name);
		for (char *p = shown; *p; p++) {
			if (*p == '_') {
				*p = '-';
			}
		}
		fprintf(f, "  %-16s %s\n", shown, c->help);
	}
	fprintf(f, "\n'handeye COMMAND --help' describes a command.\n");
}

int main(int argc, char **argv)
{
	he_init_logging(argv[0]);
	if (argc < 2) {
		usage(stderr);
		return HANDEYE_EXIT_USAGE;
	}
	if (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h") || !strcmp(argv[1], "help")) {
		usage(stdout);
		return HANDEYE_EXIT_OK;
	}
	for (const struct command *c = commands; c->name; c++) {
		if (name_matches(argv[1], c->name)) {
			return c->run(argc - 1, argv + 1);
		}
	}
	fprintf(stderr, "handeye: unknown command '%s'\n", argv[1]);
	usage(stderr);
	return HANDEYE_EXIT_USAGE;
}
