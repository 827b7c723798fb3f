// What must be drawn again: the plan (on the next animation frame) and the responder list
// (on the next quarter-second tick). Owns the two flags; whoever changes what they show
// raises them, the frame loop and the tick take them.

let plan = true;
let list = true;

/** The plan shows something else now. */
export function redrawPlan() { plan = true; }

/** The plan and the list both do. */
export function redrawAll() { plan = list = true; }

/** Whether the plan was to be drawn again; lowers the flag. */
export function takePlan() {
  const was = plan;
  plan = false;
  return was;
}

/** Whether the list was to be drawn again; lowers the flag. */
export function takeList() {
  const was = list;
  list = false;
  return was;
}
