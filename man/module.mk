# man/: the manual pages, written in roff man(7) (no build step):
# handeyed(8), handeyectl(1), handeye(1), handeyed.conf(5).
# `make install` puts them under $(DESTDIR)$(PREFIX)/share/man/man{1,5,8},
# their /usr/local/ paths rewritten for PREFIX (as the unit's are);
# tests/e2e/manpages.sh renders each with `man --warnings` and checks them
# against the programs' --help and daemon/config.c's keys.
MAN_PAGES := $(wildcard man/*.1 man/*.5 man/*.8)
MANDIR    ?= $(PREFIX)/share/man

.PHONY: install-man
install: install-man

install-man: $(MAN_PAGES)
	$(INSTALL) -d $(DESTDIR)$(MANDIR)/man1 $(DESTDIR)$(MANDIR)/man5 $(DESTDIR)$(MANDIR)/man8
	for p in $(MAN_PAGES); do \
		d=$(DESTDIR)$(MANDIR)/man$${p##*.}/$${p##*/}; \
		sed -e 's|/usr/local/|$(PREFIX)/|g' $$p > $$d && chmod 644 $$d || exit 1; \
	done
