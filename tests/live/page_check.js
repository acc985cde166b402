// The live page's script (view/src/page.html) run in Node with a stand-in canvas and
// WebSocket: it subscribes to the scene and the robots' figures, shows the plan time, drops a
// robot that is not renewed after its lifetime even when nothing more comes, and says when the
// run ended (close code 1001). Prints "page ok" or exits non-zero.
// Usage: node page_check.js PAGE.html
"use strict";
const fs = require("fs");
const page = fs.readFileSync(process.argv[2], "utf8");
const script = page
  .slice(page.indexOf("<script>\n") + 9, page.lastIndexOf("</script>"))
  .replace("/*ROBOT_COLOURS*/[]", '["#d62728","#1f77b4","#2ca02c","#ff7f0e"]');

// What the page's script finds in a browser.
const stand_ins = `
const noop = () => {};
const ctxStub = new Proxy({}, {get: (t, k) => (k in t ? t[k] : noop), set: (t, k, v) => { t[k] = v; return true; }});
global.document = {getElementById: () => ({getContext: () => ctxStub, width: 0, height: 0})};
global.window = {innerWidth: 900, innerHeight: 800, addEventListener: noop};
global.location = {host: "x"};
let sockets = [];
global.WebSocket = class { constructor() { sockets.push(this); this.sent = []; } send(m) { this.sent.push(m); } };
`;

// The checks, run in the page's scope (they read its state).
const checks = `
const ws = sockets[0];
ws.onopen();
ws.onmessage({data: JSON.stringify({op: "serverInfo"})});
ws.onmessage({data: JSON.stringify({op: "advertise", channels: [{id: 1, topic: "/scene"}, {id: 2, topic: "/robots/0/figures"}, {id: 3, topic: "/poses"}]})});
const sub = JSON.parse(ws.sent[0]);
if (sub.subscriptions.length !== 2) throw new Error("subscriptions " + ws.sent[0]);
function bin(id, t, obj) {
  const body = new TextEncoder().encode(JSON.stringify(obj));
  const b = new ArrayBuffer(13 + body.length);
  const v = new DataView(b);
  v.setUint8(0, 1); v.setUint32(1, id, true); v.setBigUint64(5, BigInt(Math.round(t * 1e9)), true);
  new Uint8Array(b, 13).set(body);
  return {data: b};
}
const arena = {id: "arena", timestamp: {sec: 10, nsec: 0}, lifetime: {sec: 0, nsec: 0}, lines: [{points: [{x:0,y:0},{x:1,y:0},{x:1,y:1},{x:0,y:1}], color: {r:0,g:0,b:0,a:1}}], triangles: [], cylinders: []};
const robot = (t) => ({id: "robot/0", timestamp: {sec: t, nsec: 0}, lifetime: {sec: 0, nsec: 500000000}, cylinders: [{pose: {position: {x: 0.5, y: 0.5}, orientation: {z: 0, w: 1}}, size: {x: 0.07}, color: {r:1,g:0,b:0,a:1}}], lines: [], triangles: [], spheres: [], texts: []});
ws.onmessage(bin(1, 10, {deletions: [], entities: [arena, robot(10)]}));
if (!entities.has("robot/0")) throw new Error("robot not drawn");
if (phase() !== "before the plan (waiting, gathering)") throw new Error(phase());
ws.onmessage(bin(2, 10.1, {robot: 0, speed_m_s: 0.1, plan_time_s: 3.25}));
if (phase() !== "plan time 3.2 s" && phase() !== "plan time 3.3 s") throw new Error(phase());
// Nothing more comes: after the lifetime, the robot goes.
setTimeout(() => {
  if (entities.has("robot/0")) { console.log("FAIL: robot still drawn"); process.exit(1); }
  ws.onclose({code: 1001});
  if (phase() !== "the run ended") { console.log("FAIL " + phase()); process.exit(1); }
  console.log("page ok");
  process.exit(0);
}, 900);
`;

require("vm").runInThisContext(stand_ins + script + checks);
