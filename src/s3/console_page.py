"""The operator console's page: HTML, CSS and a small script that draws the state the server
pushes over the websocket and sends the operator's commands (protocol: ``s3.console_server``).

E-stop: the red button at the top is always visible; the space bar presses it, except while
typing in a text field (a prompt holds spaces).
"""

PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>S3 operator console</title>
<style>
body{font-family:sans-serif;margin:0;background:#f4f4f4;color:#222}
header{position:sticky;top:0;z-index:10;background:#222;color:#eee;padding:8px 12px;
 display:flex;gap:16px;align-items:center}
#estop{background:#d00;color:#fff;font-size:20px;font-weight:bold;border:3px solid #fff;
 padding:10px 24px;border-radius:8px;cursor:pointer}
#bridge-state{font-size:20px;font-weight:bold;padding:4px 10px;border-radius:4px;background:#555}
#bridge-state.DAMPING{background:#c60}#bridge-state.ARMED{background:#070}
#bridge-state.STREAMING{background:#07c}#bridge-state.DISARMED{background:#555}
main{display:grid;grid-template-columns:360px 1fr;gap:12px;padding:12px}
section{background:#fff;border:1px solid #ccc;border-radius:6px;padding:10px;margin-bottom:12px}
h2{font-size:16px;margin:0 0 8px}
textarea{width:100%;box-sizing:border-box}
#error{color:#fff;background:#b00;padding:6px;border-radius:4px;display:none;margin-top:6px}
#info{color:#060;margin-top:6px}
table{border-collapse:collapse;font-size:12px;width:100%}
th,td{border:1px solid #ddd;padding:2px 4px;text-align:left;white-space:nowrap}
th{cursor:pointer;background:#eee}
tr.chosen td{background:#dfd;font-weight:bold}
.req{border:1px solid #ccc;border-radius:4px;padding:6px;margin-bottom:8px}
.req.done{border-color:#070}.req.failed,.req.refused{border-color:#b00}
.state{font-weight:bold}
#replay{overflow-x:auto}.replay-error{color:#b00}
</style></head><body>
<header>
 <button id="estop" title="e-stop (space bar)">E-STOP</button>
 <span>bridge <span id="bridge-state">unknown</span></span>
 <span id="bridge-detail"></span>
 <span>LowState age <span id="lowstate-age">-</span></span>
 <span>motors <span id="motor-temperature">-</span> · supply <span id="supply-voltage">-</span></span>
 <span id="arm-box"><button id="arm">Arm…</button> <button id="disarm">Disarm…</button>
  <span id="confirm-box" style="display:none">
   <button id="confirm">Confirm</button> <button id="cancel-confirm">Cancel</button></span></span>
 <span id="link-state">connecting…</span>
</header>
<main>
<div>
 <section><h2>Prompt</h2>
  <textarea id="text" rows="3" placeholder="a person waves"></textarea>
  <label>N <input id="n" type="number" value="4" style="width:5em"></label>
  <label>seed <input id="seed" type="number" value="0" style="width:6em"></label><br>
  <label>options (KEY=VALUE per line)<textarea id="options" rows="2"></textarea></label><br>
  <label><input id="execute-now" type="checkbox"> execute on the robot at once</label><br>
  <button id="submit">Send</button>
  <div id="error" role="alert"></div><div id="info"></div>
 </section>
 <section><h2>Session</h2>
  <div>recording: <code id="mcap">-</code></div>
  <div>selector session log: <code id="session-dir">-</code></div>
  <div><a id="log-link" href="log">download the console log</a></div>
  <div id="notices"></div>
 </section>
</div>
<div><section><h2>3D view <span id="view-note"></span></h2>
 <iframe id="view" title="3D view" style="width:100%;height:520px;border:0;display:none"></iframe>
 </section>
 <section><h2>Requests</h2><div id="requests">none yet</div></section>
 <section><h2>Replay report of the executed clips</h2>
  <div id="replay">after the first executed clip: simulated against executed tracking error</div>
 </section></div>
</main>
<script>
const token = new URLSearchParams(location.search).get("token");
const q = token ? "?token=" + encodeURIComponent(token) : "";
document.getElementById("log-link").href = "log" + q;
let ws, state = null, pendingConfirm = null;
const sortBy = {};  // request id -> [column, direction]
function $(id){return document.getElementById(id)}
function showError(msg){const e=$("error"); e.textContent=msg; e.style.display=msg?"block":"none"}
function send(cmd){ if(!ws||ws.readyState!==1){showError("not connected to the console"); return}
  ws.send(JSON.stringify(cmd)) }
window.consoleSend = send;
function connect(){
  ws = new WebSocket((location.protocol==="https:"?"wss://":"ws://")+location.host+"/ws"+q);
  ws.onopen = ()=>{$("link-state").textContent="connected"};
  ws.onclose = ()=>{$("link-state").textContent="disconnected; retrying"; setTimeout(connect,1000)};
  ws.onmessage = (ev)=>{const m=JSON.parse(ev.data);
    if(m.type==="state"){state=m; draw()}
    else if(m.type==="error"){showError(m.message); $("info").textContent=""}
    else if(m.type==="ok"){showError(""); $("info").textContent=m.message}};
}
function estop(){send({op:"estop"})}
$("estop").onclick = estop;
document.addEventListener("keydown",(ev)=>{
  const t=ev.target.tagName; if(ev.code==="Space" && t!=="TEXTAREA" && t!=="INPUT"){
    ev.preventDefault(); estop()}});
function ask(op){pendingConfirm=op; $("confirm").textContent="Confirm "+op;
  $("confirm-box").style.display="inline"}
$("arm").onclick=()=>ask("arm"); $("disarm").onclick=()=>ask("disarm");
$("confirm").onclick=()=>{send({op:pendingConfirm}); $("confirm-box").style.display="none"};
$("cancel-confirm").onclick=()=>{pendingConfirm=null; $("confirm-box").style.display="none"};
$("submit").onclick=()=>send({op:"submit",text:$("text").value,n:$("n").value,
  seed:$("seed").value,options:$("options").value,execute:$("execute-now").checked});
function openView(){  // loaded on first use: a WebGL scene costs the browser while shown
  const frame=$("view");  // the console's server relays viser under /view/
  if(state.session.view&&frame.style.display==="none"){
    frame.src="view/"+q; frame.style.display="block"}}
function cellValue(c){const x=parseFloat(c); return isNaN(x)?c:x}
function canRun(r){return r.state==="done"&&!r.execute}
function table(r){
  if(!r.rows.length) return "";
  const [col,dir]=sortBy[r.request_id]||[-1,1];
  const rows=r.rows.slice();
  if(col>=0) rows.sort((a,b)=>{const x=cellValue(a.cells[col]),y=cellValue(b.cells[col]);
    return (x<y?-1:x>y?1:0)*dir});
  let h="<table class='candidates' data-request='"+r.request_id+"'><tr><th></th>";
  state.columns.forEach((c,i)=>{h+="<th data-col='"+i+"'>"+esc(c)+(col===i?(dir>0?" ▲":" ▼"):"")+"</th>"});
  h+="</tr>";
  rows.forEach(row=>{h+="<tr class='"+(row.chosen?"chosen":"")+"'><td>"+(row.chosen?"▶":"")+
    " <button class='view' data-request='"+esc(r.request_id)+"' data-cand='"+row.key[0]+
    "' data-ret='"+esc(row.key[1])+"'>view</button>"+
    (canRun(r)&&row.executable&&!row.chosen?" <button class='execute-row' data-request='"+
     esc(r.request_id)+"' data-cand='"+row.key[0]+"' data-ret='"+esc(row.key[1])+
     "' title='execute this candidate instead of the selector&#39;s choice'>execute</button>":"")+
    "</td>";
    row.cells.forEach(c=>{h+="<td>"+esc(c)+"</td>"}); h+="</tr>"});
  return h+"</table>";
}
function esc(s){return String(s).replace(/[&<>'"]/g,c=>({"&":"&amp;","<":"&lt;",">":"&gt;","'":"&#39;",'"':"&quot;"}[c]))}
function draw(){
  const b=state.bridge; const s=$("bridge-state"); s.textContent=b.state; s.className=b.state;
  $("bridge-detail").textContent=(b.estop_latched?"E-STOP LATCHED · ":"")+b.reason+
    (b.robot?" · "+b.robot+" / "+b.policy:"");
  $("lowstate-age").textContent=(b.lowstate_age<0?"none":(b.lowstate_age*1000).toFixed(0)+" ms")+
    (b.bridge_message_age>=0?" (reported "+b.bridge_message_age.toFixed(1)+" s ago)":"");
  $("motor-temperature").textContent=b.max_motor_temperature===null?"temperature not reported":
    "max "+b.max_motor_temperature.toFixed(0)+" °C";
  $("supply-voltage").textContent=b.supply_voltage===null?"voltage not reported":
    b.supply_voltage.toFixed(1)+" V";
  $("mcap").textContent=state.session.mcap||"-";
  $("session-dir").textContent=state.session.session_dir||"-";
  $("view-note").textContent=state.session.view?"(left: reference, right: simulated rollout; "+
    "'view' on a row below)":"(this console runs without one)";
  $("notices").innerHTML=state.notices.map(n=>"<div>"+esc(n)+"</div>").join("");
  drawReplay();
  drawRequests();
}
let replayDrawn=null;
function drawReplay(){
  const r=state.replay, j=JSON.stringify(r);
  if(!r||j===replayDrawn) return;
  replayDrawn=j;
  let h="<div>of <code>"+esc(r.log)+"</code></div>";
  if(r.error) h+="<div class='replay-error'>"+esc(r.error)+"</div>";
  else if(!r.rows.length) h+="<div>no executed clip in the recording yet</div>";
  else{h+="<table class='replay'><tr>"+r.columns.map(c=>"<th>"+esc(c)+"</th>").join("")+"</tr>"+
    r.rows.map(row=>"<tr>"+row.map(c=>"<td>"+esc(c)+"</td>").join("")+"</tr>").join("")+
    "</table><div class='pearson'>"+esc(r.pearson)+"</div>"+
    r.problems.map(p=>"<div>"+esc(p)+"</div>").join("")}
  $("replay").innerHTML=h;
}
// Each request keeps its element, redrawn only when that request changed: a button that is
// replaced at every push could lose the operator's click.
const reqEls={}, reqDrawn={};
function drawRequests(){
  const box=$("requests");
  if(!state.requests.length){box.textContent="none yet"; return}
  if(!box.querySelector(".req")) box.textContent="";
  state.requests.forEach((r,i)=>{
    let el=reqEls[r.request_id];
    if(!el){el=reqEls[r.request_id]=document.createElement("div"); el.dataset.request=r.request_id}
    const j=JSON.stringify([r,sortBy[r.request_id]||null]);
    if(reqDrawn[r.request_id]!==j){reqDrawn[r.request_id]=j; el.className="req "+r.state;
      el.innerHTML=requestHtml(r)}
    if(box.children[i]!==el) box.insertBefore(el, box.children[i]||null);
  });
}
function requestHtml(r){
  return "<div><b>"+esc(r.request_id)+"</b> "+
    esc(r.text.slice(0,80))+" · N "+r.n+" · "+(r.execute?"execute":"dry run")+
    " · <span class='state'>"+esc(r.state)+"</span> "+esc(r.progress)+"</div>"+
    "<div class='message'>"+esc(r.message)+(r.reason&&r.reason!==r.message?" · "+esc(r.reason):"")+
    (r.executed_as?" · executed as "+esc(r.executed_as):"")+
    (r.operator_choice?" · <b class='operator-choice'>operator's choice: candidate "+
     r.operator_choice[0]+" / "+esc(r.operator_choice[1])+"</b>":"")+"</div>"+
    (canRun(r)?"<button class='execute' data-request='"+r.request_id+"'>Execute the choice</button>":"")+
    table(r);
}
$("requests").addEventListener("click",(ev)=>{
  const t=ev.target;
  if(t.classList.contains("execute")) send({op:"execute",request_id:t.dataset.request});
  if(t.classList.contains("execute-row")) send({op:"execute",request_id:t.dataset.request,
    key:[+t.dataset.cand,t.dataset.ret]});
  if(t.classList.contains("view")){openView(); send({op:"view",request_id:t.dataset.request,
    key:[+t.dataset.cand,t.dataset.ret]})}
  if(t.tagName==="TH"&&t.dataset.col!==undefined){
    const id=t.closest("table").dataset.request, c=+t.dataset.col;
    const [col,dir]=sortBy[id]||[-1,1]; sortBy[id]=[c,col===c?-dir:1]; drawRequests()}});
connect();
</script></body></html>
"""
