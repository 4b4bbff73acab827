/* scenes_builtin — the bundled scene texts (generated scenes_builtin.c), NULL-terminated,
 * in the same order. Private to the physics layer; use tcp_scene_builtin_text(). */
#ifndef TCP_SCENES_BUILTIN_H
#define TCP_SCENES_BUILTIN_H

extern const char *const tcp_scene_builtin_names_[];
extern const char *const tcp_scene_builtin_texts_[];

#endif
