# systemd/: unit, udev rules, sysusers and tmpfiles snippets, and the
# DESTDIR-aware install of everything handeyed needs:
#
#   make install [DESTDIR=/tmp/stage] [PREFIX=/usr/local]
#
# binaries -> $(PREFIX)/bin, configuration -> $(PREFIX)/etc/handeyed,
# LCM jar -> $(PREFIX)/share/handeye, README and docs/ -> $(PREFIX)/share/doc/handeyed,
# manual pages -> $(PREFIX)/share/man/man{1,5,8} (man/module.mk),
# unit, sysusers, tmpfiles, udev rules -> the systemd/udev directories below
# (under DESTDIR). The unit's paths are rewritten for PREFIX.
SYSTEMD_UNITDIR   ?= /lib/systemd/system
SYSUSERSDIR       ?= /usr/lib/sysusers.d
TMPFILESDIR       ?= /usr/lib/tmpfiles.d
UDEVRULESDIR      ?= /lib/udev/rules.d
INSTALL           ?= install

.PHONY: install-handeyed
install: install-handeyed

install-handeyed: $(B)/bin/handeyed $(B)/bin/handeyectl $(B)/bin/handeye $(LCM_JAR) proto/handeye-spy.in
	$(INSTALL) -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/etc/handeyed \
		$(DESTDIR)$(PREFIX)/share/handeye $(DESTDIR)$(PREFIX)/share/doc/handeyed \
		$(DESTDIR)$(SYSTEMD_UNITDIR) $(DESTDIR)$(SYSUSERSDIR) $(DESTDIR)$(TMPFILESDIR) \
		$(DESTDIR)$(UDEVRULESDIR)
	$(INSTALL) -m 755 $(B)/bin/handeyed $(B)/bin/handeyectl $(B)/bin/handeye $(DESTDIR)$(PREFIX)/bin/
	$(INSTALL) -m 644 $(LCM_JAR) $(DESTDIR)$(PREFIX)/share/handeye/handeye-lcm.jar
	$(call spy_sed,$(PREFIX)/share/handeye/handeye-lcm.jar) \
		proto/handeye-spy.in > $(DESTDIR)$(PREFIX)/bin/handeye-spy
	chmod 755 $(DESTDIR)$(PREFIX)/bin/handeye-spy
	test -e $(DESTDIR)$(PREFIX)/etc/handeyed/handeyed.conf || \
		$(INSTALL) -m 644 daemon/handeyed.conf $(DESTDIR)$(PREFIX)/etc/handeyed/handeyed.conf
	sed -e 's|/usr/local/|$(PREFIX)/|g' systemd/handeyed.service > $(DESTDIR)$(SYSTEMD_UNITDIR)/handeyed.service
	chmod 644 $(DESTDIR)$(SYSTEMD_UNITDIR)/handeyed.service
	$(INSTALL) -m 644 systemd/handeyed.sysusers $(DESTDIR)$(SYSUSERSDIR)/handeyed.conf
	$(INSTALL) -m 644 systemd/handeyed.tmpfiles $(DESTDIR)$(TMPFILESDIR)/handeyed.conf
	$(INSTALL) -m 644 systemd/70-handeyed.rules $(DESTDIR)$(UDEVRULESDIR)/70-handeyed.rules
	$(INSTALL) -m 644 README.md $(DESTDIR)$(PREFIX)/share/doc/handeyed/README.md
	$(INSTALL) -d $(DESTDIR)$(PREFIX)/share/doc/handeyed/docs
	$(INSTALL) -m 644 $(wildcard docs/*.md) $(DESTDIR)$(PREFIX)/share/doc/handeyed/docs/
