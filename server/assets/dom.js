// The page's elements by id, and the one-line messages under its forms. No state.

/** The element with this id. */
export const $ = (id) => document.getElementById(id);

/** Puts `text` in the message line `id` (a form's outcome or what went wrong). */
export function say(id, text) { $(id).textContent = text; }
