# Build the example with pkg-config against an installed trackcal:
#   make -C examples PKG_CONFIG_PATH=/path/to/prefix/lib/pkgconfig
# STATIC=1 links libtrackcal-client.a (self-contained: the protocol codec is inside);
# otherwise the shared library, found at run time through an rpath to the installed libdir.
PKG_CONFIG ?= pkg-config
CFLAGS ?= -O2 -g
CFLAGS += -std=c11 -Wall -Wextra $(shell $(PKG_CONFIG) --cflags trackcal-client)
LIBDIR := $(shell $(PKG_CONFIG) --variable=libdir trackcal-client)

ifeq ($(STATIC),1)
LDLIBS += $(patsubst -ltrackcal-client,-l:libtrackcal-client.a,\
            $(shell $(PKG_CONFIG) --static --libs trackcal-client))
else
LDFLAGS += -Wl,-rpath,$(LIBDIR)
LDLIBS += $(shell $(PKG_CONFIG) --libs trackcal-client)
endif

print_poses: print_poses.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ $< $(LDLIBS)

clean:
	rm -f print_poses

.PHONY: clean
